"""Lesson 01 in JupyterLab, in a real (headless) Chromium: Run > Run All Cells, then the
heightmap picture and the block-world player widget (sliders, button, picture) must render.

It starts its own JupyterLab on 127.0.0.1 (a free port, a token, ``--allow-root``, its own
settings/runtime folders, a temporary root folder holding a copy of
``solutions/01_block_world.ipynb``) and drives Chromium with Selenium and Debian's
``chromedriver``. Screenshots of the rendered player (after one press of its
"pick" button) and of the heightmap picture are saved to ``tests/artifacts/jupyterlab_nb01.png``
and ``jupyterlab_nb01_heightmap.png`` (git-ignored; the paths are printed). Skipped only when
Chromium or chromedriver is missing (``scripts/setup.sh`` installs both). About 20 s.

The student set-up: the player's action button is named for its action ("pick" with the
gripper empty, "place" while holding), and nbgrader's instructor tools (its "Create
Assignment" sidebar, "Validate" button and menu) are absent, as ``scripts/setup.sh`` leaves
the venv.

The book's measured pages in the same Chromium: the *Reproducing the paper* and *Measurements*
pages, built without the lessons into a temporary folder, must fit their text column (no
table, code block or figure wider) and the first must stay under
:data:`RESULTS_PAGE_MAX_HEIGHT`. About a minute, most of it the build.
"""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "solutions" / "01_block_world.ipynb"
ARTIFACTS = ROOT / "tests" / "artifacts"
SCREENSHOT = ARTIFACTS / "jupyterlab_nb01.png"  #: the player, after one press of "pick"
HEIGHTMAP_SCREENSHOT = ARTIFACTS / "jupyterlab_nb01_heightmap.png"
CHROME_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--window-size=1400,1600"]
TOKEN = "leo-browser-test"
RUN_TIMEOUT_S = 240

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _which(*names):
    return next((p for p in map(shutil.which, names) if p), None)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str):
    with urllib.request.urlopen(url, timeout=5) as resp:
        return resp.status, resp.read()


def _kernel_states(base: str) -> list[str]:
    """The execution state of each running kernel, as the server sees it."""
    return [k["execution_state"] for k in json.loads(_get(f"{base}/api/kernels?token={TOKEN}")[1])]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A JupyterLab server over a temporary folder with lesson 01; yields (base URL, folder)."""
    work = tmp_path_factory.mktemp("lab")
    root = work / "root"
    root.mkdir()
    shutil.copy(NOTEBOOK, root / NOTEBOOK.name)
    settings = work / "settings" / "@jupyterlab"
    (settings / "apputils-extension").mkdir(parents=True)
    (settings / "notebook-extension").mkdir(parents=True)
    # No news or update check (no network here) and no toast over the notebook; start the
    # notebook's kernel without asking.
    (settings / "apputils-extension" / "notification.jupyterlab-settings").write_text(
        json.dumps({"fetchNews": "false", "checkForUpdates": False}))
    (settings / "notebook-extension" / "tracker.jupyterlab-settings").write_text(
        json.dumps({"autoStartDefaultKernel": True}))
    port = _free_port()
    env = {**os.environ, "LEO_QUICK": "1", "JUPYTERLAB_SETTINGS_DIR": str(work / "settings"),
           "JUPYTERLAB_WORKSPACES_DIR": str(work / "workspaces"), "JUPYTER_RUNTIME_DIR": str(work / "runtime"),
           "PYTHONWARNINGS": "ignore"}
    log = (work / "lab.log").open("w")
    cmd = [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--allow-root", "--ip=127.0.0.1",
           f"--port={port}", "--port-retries=0", f"--IdentityProvider.token={TOKEN}",
           f"--ServerApp.root_dir={root}", "--ServerApp.open_browser=False",
           "--LabApp.news_url=", "--ServerApp.terminals_enabled=False"]
    proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            if proc.poll() is not None:
                pytest.fail(f"JupyterLab exited with {proc.returncode}:\n{(work / 'lab.log').read_text()[-3000:]}")
            try:
                if _get(f"{base}/api/status?token={TOKEN}")[0] == 200:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"JupyterLab did not start in 90 s:\n{(work / 'lab.log').read_text()[-3000:]}")
            time.sleep(0.5)
        yield base, root
    finally:
        try:  # shuts the kernels down too
            req = urllib.request.Request(f"{base}/api/shutdown?token={TOKEN}", method="POST")
            urllib.request.urlopen(req, timeout=10).close()
            proc.wait(timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=30)
        log.close()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    chromium = _which("chromium", "chromium-browser", "google-chrome")
    driver_path = _which("chromedriver")
    if not chromium or not driver_path:
        pytest.skip("Chromium and chromedriver are needed (apt-get install chromium chromium-driver, "
                    "or bash scripts/setup.sh)")
    try:
        from selenium import webdriver
    except ImportError:
        pytest.fail("selenium is missing from the venv: pip install -e '.[test]' (or bash scripts/setup.sh)")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in CHROME_FLAGS + [f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}"]:
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(executable_path=driver_path), options=options)
    driver.set_page_load_timeout(60)
    try:
        yield driver
    finally:
        driver.quit()


def _wait(driver, condition, timeout: float, what: str):
    """Poll ``condition(driver)`` until truthy; fail with ``what`` and a screenshot otherwise."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            value = condition(driver)
        except Exception:  # the page is still being built: stale or missing nodes
            value = None
        if value:
            return value
        time.sleep(0.5)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    driver.save_screenshot(str(ARTIFACTS / "jupyterlab_nb01_failed.png"))
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}; screenshot "
                f"{ARTIFACTS / 'jupyterlab_nb01_failed.png'}")


def _click_menu(driver, menu: str, item: str) -> None:
    from selenium.webdriver.common.by import By

    bar = [e for e in driver.find_elements(By.CSS_SELECTOR, ".lm-MenuBar-itemLabel") if e.text.strip() == menu]
    assert bar, f"no '{menu}' menu in JupyterLab's menu bar"
    bar[0].click()
    entry = _wait(driver, lambda d: [e for e in d.find_elements(By.CSS_SELECTOR, ".lm-Menu-itemLabel")
                                     if e.text.strip() == item], 10, f"the menu item {menu} > {item}")
    entry[0].click()


# JavaScript run in the page: what the notebook shows once it has run.
_STATE_JS = """
const cells = [...document.querySelectorAll('.jp-Notebook .jp-CodeCell')];
const prompts = cells.map(c => (c.querySelector('.jp-InputPrompt') || {}).textContent || '');
const widgets = [...document.querySelectorAll('.jp-OutputArea-output .jupyter-widgets')];
const imgs = [...document.querySelectorAll('.jp-OutputArea-output img')];
const widgetImgs = [...document.querySelectorAll('.jp-OutputArea-output .jupyter-widgets img, .jp-OutputArea-output img.widget-image')];
const ready = im => im.complete && im.naturalWidth > 0;
return {
  status: (document.querySelector('.jp-Notebook-ExecutionIndicator') || {dataset: {}}).dataset.status || '',
  n_cells: cells.length,
  prompts: prompts,
  heightmap_img: cells.filter(c => (c.querySelector('.jp-InputArea') || {}).textContent.includes('HB1 heightmap'))
                 .some(c => [...c.querySelectorAll('.jp-OutputArea-output img')].some(ready)),
  matplotlib_imgs: imgs.filter(im => !im.closest('.jupyter-widgets') && ready(im)).length,
  widget_roots: widgets.length,
  sliders: document.querySelectorAll('.jp-OutputArea-output .widget-slider').length,
  buttons: [...document.querySelectorAll('.jp-OutputArea-output .jupyter-widgets button')].map(b => b.textContent.trim()),
  widget_imgs: widgetImgs.filter(ready).map(im => [im.naturalWidth, im.naturalHeight]),
  errors: [...document.querySelectorAll('.jp-OutputArea-output')].map(o => o.textContent)
          .filter(t => t.includes('Traceback') || t.includes('Error:')).map(t => t.slice(0, 300)),
  passed: [...document.querySelectorAll('.jp-OutputArea-output')].filter(o => o.textContent.includes('[passed]')).length,
};
"""


# JavaScript run in the page: what of nbgrader's JupyterLab tools the page shows.
_NBGRADER_JS = """
return {
  create_assignment: !!document.getElementById('nbgrader-create_assignemnt')
                     || [...document.querySelectorAll('.lm-TabBar-tab')]
                        .some(t => (t.title + ' ' + t.textContent).includes('Create Assignment')),
  validate_buttons: document.querySelectorAll('.validate-button').length,
  menu: [...document.querySelectorAll('.lm-MenuBar-itemLabel')].some(e => e.textContent.trim() === 'Nbgrader'),
};
"""


def test_lesson01_runs_and_renders_its_pictures_and_player(lab, browser):
    from selenium.webdriver.common.by import By

    base, root = lab
    driver = browser
    start = time.monotonic()
    driver.get(f"{base}/lab/tree/{NOTEBOOK.name}?token={TOKEN}&reset")
    _wait(driver, lambda d: d.find_elements(By.CSS_SELECTOR, ".jp-NotebookPanel .jp-CodeCell"), 120,
          "the notebook to open")

    def kernel_ready(d):
        # Should JupyterLab still ask which kernel to start, take the notebook's own.
        for button in d.find_elements(By.CSS_SELECTOR, ".jp-Dialog .jp-Dialog-button.jp-mod-accept"):
            button.click()
        return _kernel_states(base) == ["idle"]

    _wait(driver, kernel_ready, 120, "the kernel to start (idle)")
    _click_menu(driver, "Run", "Run All Cells")

    def finished(d):
        state = d.execute_script(_STATE_JS)
        done = (state["status"] == "idle" and state["n_cells"] > 0 and _kernel_states(base) == ["idle"]
                and all(p.strip() not in ("[ ]:", "[*]:", "") for p in state["prompts"]))
        return state if done else None

    state = _wait(driver, finished, RUN_TIMEOUT_S, "every cell to run (kernel idle, all prompts numbered)")
    assert not state["errors"], f"cells failed in JupyterLab: {state['errors']}"
    assert state["passed"] >= 2, f"the check cells did not pass: {state}"
    # The heightmap picture (and the after-the-pick figure), drawn by matplotlib.
    assert state["heightmap_img"], f"the heightmap picture is missing: {state}"
    assert state["matplotlib_imgs"] >= 2, f"matplotlib pictures missing: {state}"
    # The player: three sliders (row, col, rotation), pick/reset buttons, its rendered picture.
    widget_state = _wait(driver, lambda d: (s := d.execute_script(_STATE_JS))["widget_imgs"] and s, 60,
                         "the player's picture to load")
    assert widget_state["widget_roots"] >= 1, widget_state
    assert widget_state["sliders"] >= 3, f"player sliders missing: {widget_state}"
    assert {"pick", "reset"} <= set(widget_state["buttons"]), f"player buttons missing: {widget_state}"
    assert "place" not in widget_state["buttons"], f"the gripper is empty: the button picks: {widget_state}"
    nbgrader = driver.execute_script(_NBGRADER_JS)
    assert not any(nbgrader.values()), (f"nbgrader's instructor tools show in the student set-up: {nbgrader}; "
                                        "scripts/setup.sh turns them off (book/instructor-guide.md)")
    width, height = widget_state["widget_imgs"][0]
    assert width > 200 and height > 100, f"the player's picture is {width} x {height}"

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    heightmap_cell = [c for c in driver.find_elements(By.CSS_SELECTOR, ".jp-Notebook .jp-CodeCell")
                      if "HB1 heightmap" in c.text][0]
    driver.execute_script("arguments[0].scrollIntoView({block: 'start'});", heightmap_cell)
    time.sleep(0.5)
    driver.save_screenshot(str(HEIGHTMAP_SCREENSHOT))

    # The widget talks to the kernel: pressing "pick" steps the env and redraws the picture.
    player = driver.find_elements(By.CSS_SELECTOR, ".jp-OutputArea-output .jupyter-widgets.widget-vbox")[0]
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", player)
    picture = player.find_element(By.CSS_SELECTOR, "img")
    before = picture.get_attribute("src")
    [b for b in player.find_elements(By.CSS_SELECTOR, "button") if b.text.strip() == "pick"][0].click()
    _wait(driver, lambda d: "step 1" in player.text and picture.get_attribute("src") != before, 60,
          "the player to step and redraw after pressing pick")
    # The button is named for the next action: "place" after a grasp, "pick" after a miss.
    label = "pick" if "nothing grasped" in player.text else "place"
    _wait(driver, lambda d: [b for b in player.find_elements(By.CSS_SELECTOR, "button") if b.text.strip() == label],
          20, f"the action button to read {label!r} after the step ({player.text!r})")
    time.sleep(0.5)
    driver.save_screenshot(str(SCREENSHOT))
    print(f"\n[browser] lesson 01 ran in JupyterLab in {time.monotonic() - start:.0f} s; screenshots "
          f"{SCREENSHOT} {HEIGHTMAP_SCREENSHOT}")
    assert SCREENSHOT.stat().st_size > 10_000 and HEIGHTMAP_SCREENSHOT.stat().st_size > 10_000


# --------------------------------------------------------------------------- the book's results page
#: The results page must be read, not scrolled through: at the 1,600 px window above a screen shows
#: about 1,500 px of it, so 15,000 px is ten screens -- the figure, five short task sections and
#: the links, a few minutes' reading (about 9,000 px now). A page that dumps raw result files or
#: draws a plot per log (once 365,103 px) fails at once.
RESULTS_PAGE_MAX_HEIGHT = 15_000
READER_PAGES = ("results", "measurements")  #: the book's measured pages, checked for width
#: A book of the pages without the lessons: the same theme and column, built in seconds.
READER_TOC = """format: jb-book
root: results
chapters:
  - file: measurements
  - file: sweeps
  - file: glossary
  - file: setup
  - file: instructor-guide
  - file: _generated/all-results
"""

_LAYOUT_JS = """
const article = document.querySelector('article.bd-article');
const style = getComputedStyle(article);
const column = article.clientWidth - parseFloat(style.paddingLeft) - parseFloat(style.paddingRight);
let widest = {width: 0, tag: '', text: ''};
for (const el of article.querySelectorAll('*')) {
  const width = Math.max(el.getBoundingClientRect().width, el.scrollWidth);
  if (width > widest.width) widest = {width: width, tag: el.tagName, text: (el.textContent || '').slice(0, 100)};
}
const tables = [...article.querySelectorAll('table')];
return {height: document.documentElement.scrollHeight, column: column, widest: widest, tables: tables.length,
        widest_table: Math.max(0, ...tables.map(t => Math.max(t.getBoundingClientRect().width, t.scrollWidth))),
        images: [...article.querySelectorAll('img')].map(im => [im.complete && im.naturalWidth > 0,
                                                                  im.getBoundingClientRect().width])};
"""


@pytest.fixture(scope="module")
def reader_book(tmp_path_factory):
    """The book's measured pages built (without the lessons) into a temporary folder; the HTML folder."""
    jupyter_book = Path(sys.executable).with_name("jupyter-book")
    if not jupyter_book.exists():
        pytest.skip(f"jupyter-book is not installed next to {sys.executable}")
    work = tmp_path_factory.mktemp("reader-book")
    shutil.copytree(ROOT / "book", work / "book", ignore=shutil.ignore_patterns("_build", "lessons", "__pycache__"))
    (work / "book" / "_toc.yml").write_text(READER_TOC)
    shutil.copy(ROOT / "README.md", work / "README.md")
    (work / "results").symlink_to(ROOT / "results", target_is_directory=True)
    res = subprocess.run([str(jupyter_book), "build", str(work / "book"), "--path-output", str(work / "out"), "-q"],
                         cwd=work, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, f"book build failed:\n{res.stdout[-4000:]}\n{res.stderr[-4000:]}"
    return work / "out" / "_build" / "html"


@pytest.mark.parametrize("page", READER_PAGES)
def test_measured_pages_fit_the_column_and_the_results_page_a_reader(browser, reader_book, page):
    """Nothing on the page (table, code, figure) is wider than the text column, every picture
    loads, and the results page stays under :data:`RESULTS_PAGE_MAX_HEIGHT`."""
    browser.get((reader_book / f"{page}.html").as_uri())
    layout = _wait(browser, lambda d: (s := d.execute_script(_LAYOUT_JS))["images"] and all(ok for ok, _ in s["images"])
                   and s, 30, f"the {page} page's pictures to load")
    print(f"\n[browser] {page}.html: height {layout['height']:,} px, column {layout['column']:.0f} px, widest "
          f"element {layout['widest']['width']:.0f} px ({layout['widest']['tag']}), {layout['tables']} tables, "
          f"widest table {layout['widest_table']:.0f} px")
    assert layout["tables"] >= 3, layout
    assert layout["widest"]["width"] <= layout["column"] + 1, \
        f"{page}: an element is wider than the {layout['column']:.0f} px column: {layout['widest']}"
    if page == "results":
        assert layout["height"] < RESULTS_PAGE_MAX_HEIGHT, f"the results page is {layout['height']:,} px tall"
        figure = max(width for _, width in layout["images"])
        assert figure >= 0.9 * layout["column"], f"the paper's figure is shown {figure:.0f} px wide, not the column's"
