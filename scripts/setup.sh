#!/usr/bin/env bash
# Set up leo-tutorial on a fresh Linux machine: system packages, a local virtual environment
# (.venv) with the CPU build of torch 2.13.0, escnn and everything the course needs.
# Safe to run again: it skips what is already done.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
command -v gfortran >/dev/null 2>&1 || need_apt+=(gfortran)          # py3nj (escnn) builds with it
command -v bwrap >/dev/null 2>&1 || need_apt+=(bubblewrap)           # leo grade's sandbox per submission
if [ "${LEO_BROWSER:-1}" = "1" ]; then                                  # the JupyterLab browser test
  command -v chromium >/dev/null 2>&1 || need_apt+=(chromium)
  command -v chromedriver >/dev/null 2>&1 || need_apt+=(chromium-driver)
fi
if [ ${#need_apt[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" = "0" ] || SUDO="sudo"
  echo "[setup] apt-get install ${need_apt[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
stamp=".venv/.leo-installed-$(cat pyproject.toml scripts/setup.sh | sha1sum | cut -c1-12)"
if [ ! -f "$stamp" ]; then
  echo "[setup] installing into .venv (a few minutes on a fresh machine)"
  quiet() { "$@" 2>&1 | { grep -v -e "is ignored: it is neither" -e "^ *$" || true; }; }
  quiet .venv/bin/pip install -q --upgrade pip
  # Pin torch first: a plain `torch` requirement can pull a multi-GB CUDA build.
  quiet .venv/bin/pip install -q "torch==2.13.0"
  quiet .venv/bin/pip install -q -e ".[test,book,sweep]"
  .venv/bin/python -m ipykernel install --sys-prefix --name python3 >/dev/null
  # escnn caches group data on first use; warm it so the first notebook is quick.
  .venv/bin/python -c "import escnn.gspaces as g; g.flipRot2dOnR2(4); g.rot2dOnR2(32)" 2>/dev/null || true
  # The student set-up: nbgrader's JupyterLab tools (Create Assignment sidebar, Validate button,
  # formgrader, course and assignment lists) off for this venv; LEO_INSTRUCTOR=1 leaves them on.
  # book/instructor-guide.md ("nbgrader's tools in JupyterLab") turns them on again.
  if [ "${LEO_INSTRUCTOR:-0}" != "1" ]; then
    .venv/bin/jupyter labextension disable --level=sys_prefix @jupyter/nbgrader >/dev/null 2>&1
    for ext in formgrader validate_assignment assignment_list course_list; do
      .venv/bin/jupyter server extension disable --sys-prefix "nbgrader.server_extensions.$ext" >/dev/null 2>&1
    done
  fi
  rm -f .venv/.leo-installed-*
  touch "$stamp"
fi
echo "[setup] ready: $(.venv/bin/python -c 'import torch, escnn, pybullet; print("torch", torch.__version__)' 2>/dev/null)"
