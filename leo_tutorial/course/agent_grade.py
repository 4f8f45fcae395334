"""Notebook 09 graded on what the student's trained agent does (``leo grade``'s agent judge).

The graded artefact of notebook 09 is the HB4 agent the student trained, not the notebook's
having run (in quick mode the grader only runs a toy version of it). The student hands in
the run folder the notebook wrote, beside the notebook, in their own submission folder::

    <student>/09_full_hb4_training.ipynb
    <student>/runs/hb4/seed<N>/config.json
                               log.jsonl
                               checkpoints/latest.json
                               checkpoints/step_<update>/state.pt    (replay.npz may be left out)

For each seed folder (at most :data:`MAX_RUNS`), the grader

1. reads it in its own process, bounded: regular files only (no links), sizes capped
   (:data:`MAX_BYTES`), JSON parsed with depth and size guarded;
2. checks that it is the course's run: ``config.json`` equals one of the instructor's run
   options (:class:`AgentJudge` ``options``: the class option, the full run) in every
   ``TrainConfig`` field but the free ones; the log's updates increase and end at that
   option's ``updates``, and so does the checkpoint ``latest.json`` names; the abstractor
   files it names are course files, looked up by name in the grader's own
   ``results/abstractors/``;
3. plays it in the sandbox (bubblewrap, a cgroup, a time limit) with the grader's program
   :mod:`leo_tutorial.course.play_run`, which reads the weights with
   ``torch.load(weights_only=True)`` (never unpickling code): the log's last evaluation is
   replayed on its own seeds and must come out within :data:`REPLAY_TOLERANCE` of the logged
   success (a log written by hand or weights swapped in after training do not), and then the
   agent plays ``episodes`` greedy episodes on held-out seeds drawn at grading time;
4. refuses the course's own recorded agents (``recorded`` patterns), recognised by what they do,
   not by their bytes: the player takes the agent's *fingerprint* -- its Q-maps and greedy actions
   on a fixed set of probe scenes (:func:`leo_tutorial.course.play_run.fingerprint`) -- and an agent
   whose fingerprint matches a recorded agent's (:data:`~leo_tutorial.course.play_run.SAME_AGENT`)
   scores 0 on both run exercises, whatever was done to its bytes (noise added to the weights, a
   re-save in float64); the weights' digest is checked as well. The fingerprints (and digests) of
   every student's runs go to the report, where two students with the same agent are flagged for
   review (:func:`similar_agents`); their points stand.

Points: the mean held-out success over the student's seed folders, read against the option's
``thresholds`` (the highest one reached). Every failure is a reason in the student's row, never
an exception out of the batch.
"""
from __future__ import annotations

import dataclasses
import json
import os
import secrets
import shutil
import stat
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from leo_tutorial.course import sandbox
from leo_tutorial.course.execute import start_session, wait_then_kill
from leo_tutorial.course.play_run import SAME_AGENT, best_match, similarity

__all__ = ["AgentJudge", "AgentOption", "MAX_RUNS", "REPLAY_TOLERANCE", "SAME_AGENT", "grade_agent",
           "load_agent_judges", "points_for", "read_run", "recorded_fingerprints", "similar_agents"]

MAX_RUNS = 3                      # seed folders graded per student (the rest are named in the reason)
REPLAY_TOLERANCE = 0.1            # |replayed - logged| success of the log's last evaluation
MAX_BYTES = {"config.json": 64 << 10, "log.jsonl": 4 << 20, "latest.json": 4 << 10, "state.pt": 256 << 20}
REPO = Path(__file__).resolve().parents[2]
ANSWER_BYTES = 4 << 20            # the end of the player's output read for its answer (fingerprints included)


@dataclass(frozen=True)
class AgentOption:
    """One run the course accepts: its ``updates`` and ``thresholds`` ``((success, points), ...)``:
    a held-out success of at least ``success`` earns ``points`` (the highest reached)."""

    updates: int
    thresholds: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class AgentJudge:
    """The agent judge of one exercise (``solutions/judges.py``: ``AGENT_JUDGES = {column: AgentJudge(...)}``).

    ``config``: the course run's ``TrainConfig`` fields (a dict; ``updates`` and
    ``epsilon_decay_updates`` come from the option). ``free``: fields left to the student.
    ``folder``: where the seed folders are, relative to the notebook's folder. ``episodes``:
    held-out episodes per seed folder. ``timeout``: seconds for playing one seed folder.
    ``fingerprint_timeout``: seconds for fingerprinting the course's recorded agents, once per
    batch; when that does not finish, no run of the batch can be told from them, so every run is
    refused with the reason (re-grade on a less busy machine, or with a larger value here) rather
    than scored on a check that did not run.
    ``recorded``: glob patterns (relative to the repository) of the course's own recorded
    checkpoints, whose weights score 0. ``abstractor_kinds``: the abstractors a graded agent may
    act with (learned ones: the perfect labels of ``abstractor="true"`` come from the simulator,
    which the paper's setting does not have).
    """

    config: dict
    options: dict[str, AgentOption]
    free: tuple[str, ...] = ()
    folder: str = "runs/hb4"
    episodes: int = 20
    timeout: float = 900.0
    fingerprint_timeout: float = 600.0
    recorded: tuple[str, ...] = ("results/runs/*/run/checkpoints/*/state.pt", "results/runs/*/run/snapshots/*.pt")
    abstractors: str = "results/abstractors"
    abstractor_kinds: tuple[str, ...] = ("invariant", "cnn")

    def option_config(self, option: AgentOption) -> dict:
        return dict(self.config, updates=option.updates, epsilon_decay_updates=max(option.updates // 2, 1))


def load_agent_judges(path: str | Path) -> dict[str, AgentJudge]:
    """``AGENT_JUDGES`` of the grader-only file ``path``, checked; {} when absent."""
    from leo_tutorial.course.judge import JudgeError, grader_module

    module = grader_module(path)
    judges = getattr(module, "AGENT_JUDGES", {}) if module is not None else {}
    if not isinstance(judges, dict) or not all(isinstance(k, str) and isinstance(v, AgentJudge)
                                               for k, v in judges.items()):
        raise JudgeError(f"{path}: define AGENT_JUDGES = {{'NN_name:grade_id': AgentJudge(...)}}")
    return judges


def points_for(success: float, thresholds: Iterable[tuple[float, float]]) -> float:
    """The points of the highest threshold ``success`` reaches (0 below them all)."""
    return max([p for rate, p in thresholds if success >= rate], default=0)


# --------------------------------------------------------------------------- reading (grader's process)
class RunRefused(ValueError):
    """The folder is not a gradable run; the message is the student's reason."""


def _regular(path: Path, name: str, why_missing: str = "") -> bytes:
    """The bytes of a regular file (never through a link), within :data:`MAX_BYTES`."""
    _regular_size(path, name, why_missing)
    return path.read_bytes()


def _json(data: bytes, name: str):
    try:
        return json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise RunRefused(f"{name} is not readable JSON") from None


def _field_diff(got: dict, want: dict, free) -> list[str]:
    return [f"{k}={got.get(k)!r} (the course's: {want[k]!r})" for k in want if k not in free and got.get(k) != want[k]]


def read_run(run_dir: str | Path, judge: AgentJudge) -> dict:
    """Check the seed folder ``run_dir`` (step 1 and 2 of the module docstring); returns
    ``{"option", "config", "state", "logged"}`` or raises :class:`RunRefused` with the reason."""
    run_dir = Path(run_dir)
    if os.path.islink(run_dir) or not run_dir.is_dir():
        raise RunRefused("not a folder")
    config = _json(_regular(run_dir / "config.json", "config.json"), "config.json")
    if not isinstance(config, dict):
        raise RunRefused("config.json is not a TrainConfig")
    matches, why = None, []
    for name, option in judge.options.items():
        diff = _field_diff(config, judge.option_config(option), judge.free)
        if not diff:
            matches = name
            break
        why.append(f"{name}: {', '.join(diff[:3])}")
    if matches is None:
        raise RunRefused("config.json is not one of the course's runs (" + "; ".join(why) + ")")
    option = judge.options[matches]
    if config.get("abstractor") not in judge.abstractor_kinds:
        raise RunRefused(f"trained with abstractor={str(config.get('abstractor'))[:20]!r}: the graded agent acts "
                         f"with a learned abstractor ({' or '.join(map(repr, judge.abstractor_kinds))})")
    rows = []
    for k, line in enumerate(_regular(run_dir / "log.jsonl", "log.jsonl").decode("utf-8", "replace").splitlines()):
        if line.strip():
            row = _json(line.encode(), f"log.jsonl line {k + 1}")
            if not isinstance(row, dict) or isinstance(row.get("step"), bool) or not isinstance(row.get("step"), int):
                raise RunRefused(f"log.jsonl line {k + 1} has no update number")
            rows.append(row)
    steps = [r["step"] for r in rows]
    if not steps or steps != sorted(set(steps)) or steps[-1] != option.updates:
        raise RunRefused(f"the log does not reach update {option.updates} in increasing updates "
                         f"(it ends at {steps[-1] if steps else None}): train the run to its end")
    last = rows[-1]
    success = last.get("eval_success")
    if isinstance(success, bool) or not isinstance(success, (int, float)) or not 0 <= success <= 1:
        raise RunRefused(f"the log's last row has no evaluation (eval_success={success!r})")
    pointer = _json(_regular(run_dir / "checkpoints" / "latest.json", "checkpoints/latest.json"), "latest.json")
    pointer = pointer if isinstance(pointer, dict) else {}
    name = pointer.get("name")
    if pointer.get("step") != option.updates or name != f"step_{option.updates:08d}":
        raise RunRefused(f"checkpoints/latest.json names {str(name)[:40]!r} at update {str(pointer.get('step'))[:20]}, "
                         f"not the run's last update {option.updates}")
    state = run_dir / "checkpoints" / name / "state.pt"
    _regular_size(state, f"checkpoints/{name}/state.pt", ": hand in the checkpoint the log ends with")
    config = dict(config, abstractor_path=_course_files(config.get("abstractor_path"), judge, ".pt"),
                  outlier_detector=_course_files(config.get("outlier_detector"), judge, ".npz"),
                  out="/nonexistent", progress=False, threads=1, async_envs=False)
    episodes = config.get("eval_episodes")
    return {"option": matches, "config": config, "state": state,
            "logged": {"update": option.updates, "success_rate": float(success), "episodes": episodes}}


def _regular_size(path: Path, name: str, why_missing: str = "") -> None:
    if any(os.path.islink(folder) for folder in list(path.parents)[:name.count("/")]):
        raise RunRefused(f"{name}: a folder on its way is a link (hand in the folders themselves)")
    try:
        info = os.lstat(path)
    except OSError:
        raise RunRefused(f"no {name}{why_missing}") from None
    if not stat.S_ISREG(info.st_mode):
        raise RunRefused(f"{name} is not a regular file (links and folders are not read)")
    limit = MAX_BYTES[path.name if path.name in MAX_BYTES else "state.pt"]
    if info.st_size > limit:
        raise RunRefused(f"{name} is {info.st_size} bytes, over the {limit} the grader reads")


def _course_files(value, judge: AgentJudge, suffix: str):
    """The grader's own copies of the course files a config names (comma-separated paths, by file name)."""
    if value is None:
        return None
    if not isinstance(value, str) or len(value) > 4000:
        raise RunRefused(f"abstractor or detector path {str(value)[:80]!r} is not a course file")
    folder = (REPO / judge.abstractors).resolve()
    mapped = []
    for part in value.split(","):
        name = Path(part.strip()).name
        path = folder / name
        if not name.endswith(suffix) or "/" in name or not path.is_file():
            raise RunRefused(f"{name!r} is not one of the course's files in {judge.abstractors}/ "
                             "(train with the course's abstractors)")
        mapped.append(str(path))
    return ",".join(mapped)


# --------------------------------------------------------------------------- the course's own agents
_RECORDED: dict[tuple, frozenset] = {}
_RECORDED_LOCK = threading.Lock()


def recorded_digests(judge: AgentJudge) -> frozenset[str]:
    """Digests of the course's recorded agents (trusted files of this repository), computed once."""
    from leo_tutorial.course.play_run import weights_digest

    with _RECORDED_LOCK:
        if judge.recorded not in _RECORDED:
            import torch

            digests = set()
            for pattern in judge.recorded:
                for path in sorted(REPO.glob(pattern)):
                    try:
                        digests.add(weights_digest(torch.load(path, map_location="cpu", weights_only=False)["agent"]))
                    except Exception:  # noqa: BLE001 -- an unreadable course file is no one's agent
                        continue
            _RECORDED[judge.recorded] = frozenset(digests)
        return _RECORDED[judge.recorded]


_RECORDED_FP: dict[tuple, tuple[list[dict], str]] = {}


def _recorded_agents(judge: AgentJudge) -> list[dict]:
    """The recorded checkpoints of ``judge`` for its task: ``{"name", "config", "state"}`` each (trusted files)."""
    agents = []
    for pattern in judge.recorded:
        for path in sorted(REPO.glob(pattern)):
            run_dir = path.parents[2] if path.name == "state.pt" else path.parents[1]
            try:
                config = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if not isinstance(config, dict) or str(config.get("task", "")).upper() != str(
                    judge.config.get("task", "")).upper():
                continue
            step = path.parent.name if path.name == "state.pt" else path.stem
            agents.append({"name": f"{run_dir.parent.name} ({step})", "config": config, "state": str(path)})
    return agents


def recorded_fingerprints(judge: AgentJudge, sandboxed: bool = True, limits: sandbox.Limits | None = None,
                          uid: int | None = None) -> tuple[list[dict], str]:
    """The fingerprints of the course's recorded agents of ``judge``'s task, ``[{"name", "fingerprint"}]``,
    and "" (or why some or all could not be taken): taken once per batch by the grader's player (a
    minute for the course's dozen agents), in the sandbox like a student's."""
    key = (judge.recorded, str(judge.config.get("task")), sandboxed)
    with _RECORDED_LOCK:
        if key not in _RECORDED_FP:
            agents = _recorded_agents(judge)
            if not agents:
                _RECORDED_FP[key] = ([], "")
            else:
                folders = sorted({str(Path(a["state"]).parent) for a in agents})
                answer = _run_player({"agents": agents}, {}, folders, judge.fingerprint_timeout, sandboxed,
                                     limits or sandbox.Limits(), uid)
                found = answer.get("fingerprints") if isinstance(answer.get("fingerprints"), dict) else {}
                errors = answer.get("errors") if isinstance(answer.get("errors"), dict) else {}
                why = answer.get("error") or "; ".join(f"{n}: {e}" for n, e in errors.items())
                _RECORDED_FP[key] = ([{"name": n, "fingerprint": fp} for n, fp in sorted(found.items())],
                                     str(why)[:500])
        return _RECORDED_FP[key]


def similar_agents(runs: dict[tuple[str, str], tuple[list[str], list[dict]]]) -> list[dict]:
    """Groups of students who handed in the same trained agent, for review.

    ``runs``: (student, notebook stem) -> (the weights' digests, the fingerprints) of the runs the
    grader played. Two students are linked when a run of one has the digest of a run of the other,
    or a fingerprint with a :func:`~leo_tutorial.course.play_run.similarity` of at least
    :data:`SAME_AGENT`; a group is a connected set. Who trained it cannot be told from the files
    (and two students who train the same seed with the same settings may get the same agent), so
    nobody loses points for it here.
    """
    keys = sorted(k for k, (digests, fps) in runs.items() if digests or fps)
    parent = {k: k for k in keys}

    def root(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for i, a in enumerate(keys):
        for b in keys[i + 1:]:
            if a[1] != b[1] or a[0] == b[0] or root(a) == root(b):
                continue
            (da, fa), (db, fb) = runs[a], runs[b]
            if set(da) & set(db) or any((similarity(x, y) or 0.0) >= SAME_AGENT for x in fa for y in fb):
                parent[root(a)] = root(b)
    groups: dict[tuple, list[str]] = {}
    for k in keys:
        groups.setdefault(root(k), []).append(k[0])
    return [{"notebook": r[1], "students": sorted(names)} for r, names in sorted(groups.items(), key=lambda g: g[0])
            if len(names) > 1]


# --------------------------------------------------------------------------- playing (in the sandbox)
_PLAYED: dict[tuple, dict] = {}  # one play per run folder, checkpoint and job (two judges of one folder)


def _play(found: dict, judge: AgentJudge, seed: int, sandboxed: bool, limits: sandbox.Limits,
          uid: int | None, recorded: list[dict]) -> dict:
    """:func:`_run_player` on the checked run, remembered for the same checkpoint file and the same job (an exercise
    and the next one judging the same folder play it once)."""
    info = os.lstat(found["state"])
    key = (str(found["state"]), info.st_mtime_ns, info.st_size, info.st_ino, seed, judge.episodes,
           json.dumps(found["config"], sort_keys=True), json.dumps(found["logged"], sort_keys=True), sandboxed,
           judge.recorded)
    if key not in _PLAYED:
        job = {"config": found["config"], "logged": found["logged"], "tolerance": REPLAY_TOLERANCE,
               "episodes": judge.episodes, "seed": seed, "recorded": recorded}
        _PLAYED[key] = _run_player(job, {"state": found["state"]}, [str((REPO / judge.abstractors).resolve())],
                                   judge.timeout, sandboxed, limits, uid)
    return dict(_PLAYED[key])


def _run_player(job: dict, files: dict[str, Path], folders: list[str], timeout: float, sandboxed: bool,
                limits: sandbox.Limits, uid: int | None) -> dict:
    """Run :mod:`play_run` on ``job`` in a sandbox; its JSON answer, or ``{"error": ...}``.

    ``files``: job key -> a file copied into the sandbox's read-only ``/graded`` (a student's
    checkpoint: a copy, never the student's own path); ``folders``: trusted folders bound read-only
    where they are (the course's abstractors, its recorded runs)."""
    scratch = Path(tempfile.mkdtemp(prefix="leo-agent-"))
    try:
        graded, work = scratch / "graded", scratch / "work"
        graded.mkdir(mode=0o755), work.mkdir()
        os.chmod(graded, 0o755)
        inside = "/graded" if sandboxed else str(graded)
        job = dict(job)
        for key, path in files.items():
            shutil.copyfile(path, graded / f"{key}.pt", follow_symlinks=False)
            os.chmod(graded / f"{key}.pt", 0o644)
            job[key] = f"{inside}/{key}.pt"
        (graded / "job.json").write_text(json.dumps(job))
        os.chmod(graded / "job.json", 0o644)
        if uid is not None:
            os.chown(work, uid, uid)
        binds = sandbox.sandbox_binds()
        bound = {dst for _, dst in binds}
        binds += [(f, f) for f in folders if os.path.isdir(f)
                  and not any(f == d or f.startswith(d.rstrip("/") + "/") for d in bound)]
        binds.append((str(graded), "/graded"))
        config = {"sandbox": sandboxed, "work_dir": str(work), "ipc_dir": None, "uid": uid if sandboxed else None,
                  "binds": binds if sandboxed else [], "env": sandbox.kernel_env(),
                  "limits": dataclasses.asdict(limits), "chown_connection_file": None,
                  "command": [sys.executable, "-m", "leo_tutorial.course.play_run", f"{inside}/job.json"]}
        cgroups, _ = sandbox.make_cgroup(f"leo-agent-{os.getpid()}-{secrets.token_hex(6)}", limits)
        config["cgroups"] = cgroups
        (scratch / "sandbox.json").write_text(json.dumps(config))
        try:
            return _wait(scratch, timeout, uid)
        finally:
            sandbox.remove_cgroup(cgroups)
    finally:
        sandbox.remove_tree(scratch)


def _wait(scratch: Path, timeout: float, uid: int | None) -> dict:
    """Start the sandbox of ``scratch/sandbox.json``, kill it after ``timeout`` s, read the player's answer."""
    argv = [sys.executable, "-I", "-S", str(Path(sandbox.__file__).resolve()), str(scratch / "sandbox.json")]
    with open(scratch / "out.txt", "wb") as out, open(scratch / "err.txt", "wb") as err:
        proc = start_session(argv, stdout=out, stderr=err)
        ended = wait_then_kill(proc, timeout, uid)  # the same start, time limit and kill as a graded kernel's
    if ended.over_time:
        return {"error": f"playing it ran over the grader's {timeout:g} s"}
    with open(scratch / "out.txt", "rb") as fh:
        fh.seek(max(0, os.path.getsize(scratch / "out.txt") - ANSWER_BYTES))
        tail = fh.read().decode("utf-8", "replace").splitlines()
    for line in reversed(tail):
        if line.startswith("{"):
            try:
                answer = json.loads(line)
            except ValueError:
                break
            if isinstance(answer, dict):
                return answer
            break
    err = (scratch / "err.txt").read_bytes()[-2000:].decode("utf-8", "replace").strip().splitlines()
    return {"error": "the grader's player gave no answer" + (f" ({err[-1][:200]})" if err else "")}


# --------------------------------------------------------------------------- one student
def _handed_in_runs(judge: AgentJudge, notebook: Path, student_folder: Path | None) -> tuple[list[Path], str]:
    """The seed folders handed in beside ``notebook`` (sorted; at most the first 100 entries looked at),
    or an empty list and the reason there are none to grade."""
    where = f"{judge.folder}/seed<N>/"
    if student_folder is None:
        return [], (f"no trained agent: a notebook outside a student's folder cannot carry a run; hand in "
                    f"your folder with the notebook and {where} beside it")
    top = Path(notebook).parent / judge.folder
    if any(os.path.islink(p) for p in [top, *top.parents] if str(p).startswith(str(student_folder))):
        return [], f"no trained agent: {judge.folder} is a link (hand in the folder itself)"
    folders = []
    if top.is_dir():
        with os.scandir(top) as entries:
            for k, entry in enumerate(entries):
                if k >= 100:  # a folder of thousands of entries is not a set of seed runs
                    break
                if entry.is_dir(follow_symlinks=False):
                    folders.append(top / entry.name)
    if not folders:
        return [], f"no trained agent: hand in the run folder(s) {where} beside the notebook"
    return sorted(folders), ""


def grade_agent(judge: AgentJudge, notebook: Path, student_folder: Path | None, max_points: float, seed: int,
                *, sandboxed: bool = True, limits: sandbox.Limits | None = None, uid: int | None = None) -> dict:
    """The exercise's result for the runs handed in beside ``notebook``: ``points``, ``reason``
    (empty when full marks), ``runs`` (per seed folder: option, replay, held-out success or the
    reason it was refused), and, of every run the grader played, the weights' ``digests`` and the
    ``fingerprints`` (for :func:`similar_agents`) and the ``recorded`` agents it matched.
    ``student_folder``: the student's own submission folder (None for a notebook outside one,
    which cannot carry a run)."""
    limits = limits or sandbox.Limits()
    result = {"points": 0, "max_points": max_points, "reason": "", "judged": True, "runs": {}, "digests": [],
              "fingerprints": [], "recorded": []}
    folders, why = _handed_in_runs(judge, notebook, student_folder)
    if why:
        result["reason"] = why
        return result
    graded = folders[:MAX_RUNS]
    successes, option, rng = [], None, __import__("random").Random(seed)
    for run_dir in graded:
        name = run_dir.name[:80]
        try:
            found = read_run(run_dir, judge)
        except RunRefused as exc:
            result["runs"][name] = {"refused": str(exc)}
            continue
        held_seed = 10_000_000 + 1_000 * rng.randrange(10 ** 6)
        recorded, recorded_why = recorded_fingerprints(judge, sandboxed, limits, uid)
        if recorded_why:  # the recorded agents are not all fingerprinted: this run cannot be told from them
            result["runs"][name] = {"option": found["option"], "logged": found["logged"],
                                    "refused": f"the grader could not fingerprint the course's recorded agents "
                                               f"({recorded_why[:300]}), so it cannot tell this run from them: "
                                               "not scored; re-grade on a less busy machine, or raise the agent "
                                               "judge's fingerprint_timeout in solutions/judges.py"}
            continue
        answer = _play(found, judge, held_seed, sandboxed, limits, uid, recorded)
        fp = answer.pop("fingerprint", None)
        record = {"option": found["option"], "logged": found["logged"], **answer}
        if isinstance(fp, dict):
            record["fingerprint"] = {"probe": fp.get("probe"), "states": fp.get("states")}
            result["fingerprints"].append(fp)
        if isinstance(answer.get("digest"), str):
            result["digests"].append(answer["digest"])
        match = best_match(fp, recorded) if isinstance(fp, dict) else None
        if "error" in answer:
            record["refused"] = f"could not be played: {answer['error']}"
        elif match is not None or answer.get("digest") in recorded_digests(judge):
            which = match["name"] if match else "the same weights, byte for byte"
            record["recorded"] = match or {"name": which, "similarity": 1.0}
            result["recorded"].append(which)
            record["refused"] = ("this is one of the course's recorded agents, not yours (" + which +
                                 (f": its Q-maps on the grader's probe scenes correlate {match['similarity']:.2f} "
                                  "with it" if match else "") + ")")
        elif "held_out" not in answer:
            record["refused"] = (f"the checkpoint does not replay the log: its last evaluation (update "
                                 f"{found['logged']['update']}) logged {found['logged']['success_rate']:.2f}, the "
                                 f"same weights on the same seeds give {answer['replay']['success_rate']:.2f}")
        else:
            successes.append(answer["held_out"]["success_rate"])
            option = found["option"] if option in (None, found["option"]) else "mixed"
        result["runs"][name] = record
    refused = {n: r["refused"] for n, r in result["runs"].items() if "refused" in r}
    extra = f"; {len(folders) - MAX_RUNS} more seed folders not graded" if len(folders) > MAX_RUNS else ""
    if refused:
        result["reason"] = "no trained agent: " + "; ".join(f"{n}: {why}" for n, why in refused.items()) + extra
        return result
    if option == "mixed":
        result["reason"] = "the seed folders are runs of different options: hand in one option's runs"
        return result
    success = sum(successes) / len(successes)
    thresholds = judge.options[option].thresholds
    result["points"] = min(points_for(success, thresholds), max_points)
    result["success_rate"] = round(success, 4)
    result["option"] = option
    if result["points"] < max_points:
        need = min((rate for rate, p in thresholds if p > result["points"]), default=None)
        result["reason"] = (f"your agent ({option} option) built the house in {success:.0%} of "
                            f"{judge.episodes * len(successes)} held-out episodes"
                            + (f"; {need:.0%} earns more" if need is not None else "") + extra)
    return result
