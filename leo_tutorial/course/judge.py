"""Hidden tests judged outside the student's process.

A check cell that runs inside the student's kernel can be talked out of failing (an AST
transformer that drops ``assert``, a custom exception handler, a patched check module). So
``leo grade`` does not take a graded cell's clean run as proof: for every exercise with a
:class:`Judge`, after the notebook has run, the runner sends one *probe* cell into the kernel
(code generated now, never shipped) that calls the student's function on inputs the grader
has just drawn (``cases(rng)`` with a seed chosen per run), and sends back only the encoded
return values -- as a ``display_data`` output over the kernel's own ZMQ channel, read by the
runner, which passes it to the grader over its private pipe. The grader computes the
reference values *in its own process* (``reference``, from the grader-only ``judges.py`` next
to the solutions notebooks, which the sandbox cannot see) and compares. A kernel may print
anything, but without computing the right answers for inputs it has never seen it cannot
match them.

Values cross the boundary as JSON (:data:`CODEC` -- numbers, strings, lists, tuples, dicts,
numpy arrays of plain dtypes, torch tensors as arrays); the grader never unpickles or
evaluates anything the kernel sends, and caps its size.

A course's ``judges.py`` defines ``JUDGES = {"NN_name:check_grade_id": Judge(...), ...}``.

``leo grade`` sends the probes of the exercises with a library twin to a second kernel that never
had the twins' code (:mod:`leo_tutorial.course.twin_kernel`); there the twins' poison and the kill
of other processes (:func:`probe_source`) are a second line of defence, kept because they cost little.
"""
from __future__ import annotations

import json
import os
import secrets
import textwrap
import types
from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["CODEC", "Judge", "JudgeError", "decode", "encode", "grader_module", "load_judges", "probe_source",
           "verdict"]

#: Encoder / decoder shared by the grader and the probe (executed on both sides from this one text).
CODEC = r'''
def _leo_encode(value, depth=0):
    import math
    if depth > 50:
        raise ValueError("nested too deep")
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return value if abs(value) < 2 ** 63 else {"__int__": str(value)}
    if isinstance(value, float):
        return value if math.isfinite(value) else {"__float__": repr(value)}
    if isinstance(value, complex):
        return {"__complex__": [_leo_encode(value.real), _leo_encode(value.imag)]}
    if isinstance(value, tuple):
        return {"__tuple__": [_leo_encode(v, depth + 1) for v in value]}
    if isinstance(value, list):
        return [_leo_encode(v, depth + 1) for v in value]
    if isinstance(value, dict):
        return {"__dict__": [[_leo_encode(k, depth + 1), _leo_encode(v, depth + 1)] for k, v in value.items()]}
    try:
        import numpy as np
    except ImportError:
        np = None
    if np is not None and type(value).__module__.startswith("torch"):
        try:
            value = value.detach().cpu().numpy()
        except Exception:
            pass
    if np is not None and isinstance(value, np.ndarray):
        if value.dtype.kind not in "biufc":
            return {"__type__": f"ndarray[{value.dtype}]"}
        import base64
        arr = np.ascontiguousarray(value)
        return {"__nd__": arr.dtype.str, "shape": list(arr.shape), "data": base64.b64encode(arr.tobytes()).decode()}
    if np is not None and isinstance(value, np.generic) and np.dtype(type(value)).kind in "biufc":
        return {"__np__": np.dtype(type(value)).str, "value": _leo_encode(value.item())}
    return {"__type__": type(value).__module__ + "." + type(value).__qualname__}


def _leo_decode(value, depth=0):
    import math
    if depth > 50:
        raise ValueError("nested too deep")
    if isinstance(value, list):
        return [_leo_decode(v, depth + 1) for v in value]
    if not isinstance(value, dict):
        return value
    if "__tuple__" in value:
        return tuple(_leo_decode(v, depth + 1) for v in value["__tuple__"])
    if "__dict__" in value:
        return {_leo_decode(k, depth + 1): _leo_decode(v, depth + 1) for k, v in value["__dict__"]}
    if "__int__" in value:
        return int(value["__int__"][:400])
    if "__float__" in value:
        return float(value["__float__"])
    if "__complex__" in value:
        re_, im_ = value["__complex__"]
        return complex(_leo_decode(re_), _leo_decode(im_))
    import numpy as np
    if "__nd__" in value:
        import base64
        dtype = np.dtype(value["__nd__"])
        if dtype.kind not in "biufc":
            raise ValueError(f"refused dtype {dtype}")
        shape = tuple(int(s) for s in value["shape"])
        return np.frombuffer(base64.b64decode(value["data"]), dtype=dtype).reshape(shape).copy()
    if "__np__" in value:
        dtype = np.dtype(value["__np__"])
        if dtype.kind not in "biufc":
            raise ValueError(f"refused dtype {dtype}")
        return dtype.type(_leo_decode(value["value"]))
    if "__type__" in value:
        return _LeoOpaque(str(value["__type__"])[:200])
    raise ValueError("unknown encoded value")


class _LeoOpaque:
    """A value the codec cannot carry (its type name only); equal to nothing."""
    def __init__(self, name):
        self.name = name
    def __repr__(self):
        return f"<{self.name}>"
    def __eq__(self, other):
        return False
    __hash__ = None
'''

_codec: dict = {}
exec(compile(CODEC, "<leo codec>", "exec"), _codec)  # noqa: S102 - our own constant text
encode: Callable[[Any], Any] = _codec["_leo_encode"]
decode: Callable[[Any], Any] = _codec["_leo_decode"]
MIME = "application/vnd.leo-judge+json"
MAX_RESULT_CHARS = 20_000_000


class JudgeError(ValueError):
    """A judges.py that cannot be used (bad entries), with what to fix."""


@dataclass(frozen=True)
class Judge:
    """A hidden test run by the grader on inputs it draws at grading time.

    ``function``: the name the student's function has in the notebook. ``cases(rng)``: a list
    of argument tuples (or dicts of keyword arguments) drawn with the ``numpy`` Generator
    ``rng`` (seeded freshly per grading run). ``reference``: computes the expected value *in
    the grader's process*. ``compare(got, expected)``: None when right, else a short reason
    (default: the checks' tolerance comparison with ``rtol``/``atol``). ``adapt``: optional
    kernel-side expression of ``fn`` giving what to call instead (e.g.
    ``"lambda *a: tuple(map(list, fn(*a)))"``). ``inputs_unchanged``: also fail when the
    function modified its arguments.

    ``value``: ``function`` names a notebook variable that need not be callable (e.g. the
    list of run folders); ``adapt`` then turns it into what is called. ``prelude``:
    kernel-side code run inside the probe before ``adapt`` (helpers it uses, e.g. building
    functions or escnn field types from the plain values the cases carry). ``mode``: call
    ``cases(rng, quick)`` with the grading mode (``quick``: every notebook runs with
    ``LEO_QUICK=1``), for hidden tests whose reference depends on it.
    """

    function: str
    cases: Callable[[Any], list]
    reference: Callable[..., Any]
    compare: Callable[[Any, Any], str | None] | None = None
    rtol: float = 1e-7
    atol: float = 0.0
    adapt: str = ""
    inputs_unchanged: bool = False
    value: bool = False
    prelude: str = ""
    mode: bool = False

    def __post_init__(self):
        if not isinstance(self.function, str) or not self.function.isidentifier():
            raise JudgeError(f"Judge(function={self.function!r}): give the name of the student's function")
        if not callable(self.cases) or not callable(self.reference):
            raise JudgeError(f"Judge({self.function}): cases and reference must be callables")
        if self.value and not self.adapt:
            raise JudgeError(f"Judge({self.function}, value=True): give adapt, what to call with the value")

    def draw(self, rng: Any, quick: bool = True) -> list:
        """The cases of one grading run (``quick``: the grading mode, passed on when ``mode``)."""
        return list(self.cases(rng, quick) if self.mode else self.cases(rng))


def grader_module(path: str | os.PathLike) -> types.ModuleType | None:
    """The grader-only file ``path`` (``solutions/judges.py``) run as a module; None when absent."""
    import importlib.util
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        return None
    spec = importlib.util.spec_from_file_location(f"_leo_judges_{abs(hash(str(path.resolve())))}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_judges(path: str | os.PathLike) -> dict[str, Judge]:
    """``JUDGES`` of the grader-only file ``path`` (``solutions/judges.py``), checked; {} when absent."""
    module = grader_module(path)
    if module is None:
        return {}
    judges = getattr(module, "JUDGES", None)
    if not isinstance(judges, dict) or not all(isinstance(k, str) and isinstance(v, Judge) for k, v in judges.items()):
        raise JudgeError(f"{path}: define JUDGES = {{'NN_name:grade_id': Judge(...)}}")
    return judges


def _normalise(case) -> tuple[tuple, dict]:
    if isinstance(case, tuple):
        return case, {}
    if isinstance(case, dict):
        return (), dict(case)
    return (case,), {}


#: Kernel-side code of a probe that poisons the library's twins of its exercise while it calls the
#: student's function (see :func:`probe_source`). Runs inside the probe function, before the calls.
_POISON = r'''
import builtins as _leo_b, gc as _leo_gc, sys as _leo_sys
_leo_codes, _leo_poison = {}, {}
for _leo_n in _leo_names:
    _leo_ns = {}
    exec("def _leo_twin(*args, **kwargs):\n    import builtins\n"
         f"    builtins.__dict__.setdefault('_leo_twin_reached', []).append({_leo_n!r})\n"
         f"    raise RuntimeError('leo grade: the library\\'s own {_leo_n} was called')\n", _leo_ns)
    _leo_poison[_leo_n] = _leo_ns["_leo_twin"].__code__
for _leo_mname, _leo_mod in list(_leo_sys.modules.items()):
    if _leo_mod is None or not (_leo_mname == "leo_tutorial" or _leo_mname.startswith("leo_tutorial.")):
        continue
    for _leo_obj in list(getattr(_leo_mod, "__dict__", {}).values()):
        for _leo_f in [_leo_obj, *(list(vars(_leo_obj).values()) if isinstance(_leo_obj, type) else [])]:
            _leo_f = getattr(_leo_f, "__func__", _leo_f)
            _leo_c = getattr(_leo_f, "__code__", None)
            if _leo_c is not None and getattr(_leo_f, "__name__", None) in _leo_poison \
                    and str(getattr(_leo_f, "__module__", "")).startswith("leo_tutorial"):
                _leo_codes[(_leo_c.co_filename, _leo_c.co_qualname)] = _leo_f.__name__
# every function object with a twin's code (the library's own, and copies or reloads of it)
_leo_swaps = [(_leo_f, _leo_f.__code__, _leo_poison[_leo_codes[(_leo_f.__code__.co_filename,
                                                                 _leo_f.__code__.co_qualname)]])
              for _leo_f in _leo_gc.get_objects()
              if type(_leo_f) is type(_leo_probe_poisoned) and not _leo_f.__closure__
              and (_leo_f.__code__.co_filename, _leo_f.__code__.co_qualname) in _leo_codes]
_leo_b.__dict__["_leo_twin_reached"] = []


def _leo_watch(frame, event, arg, _codes=_leo_codes, _b=_leo_b):
    """Profile hook during the calls: a twin's code run from a function made after the scan (a reload)."""
    if event == "call":
        _name = _codes.get((frame.f_code.co_filename, frame.f_code.co_qualname))
        if _name is not None:
            _b.__dict__.setdefault("_leo_twin_reached", []).append(_name)
'''


#: Kill every other process of the sandbox (its own PID namespace): a process forked from the
#: kernel before the twins were poisoned holds their real code in its copy of the memory.
#: Processes it may not signal (the namespace's init, owned by root) and zombies are left.
_KILL_OTHERS = r'''
def _leo_kill_others(_time=__import__("time"), _os=__import__("os"), _signal=__import__("signal")):
    _me, _spared, _until = _os.getpid(), {1}, _time.monotonic() + 3
    while _time.monotonic() < _until:
        _others = []
        for _p in _os.listdir("/proc"):
            if not _p.isdigit() or int(_p) == _me or int(_p) in _spared:
                continue
            try:
                with open(f"/proc/{_p}/stat", encoding="ascii", errors="replace") as _fh:
                    if _fh.read().rsplit(")", 1)[-1].split()[0] in ("Z", "X"):
                        continue
                _os.kill(int(_p), _signal.SIGKILL)
                _others.append(_p)
            except PermissionError:
                _spared.add(int(_p))
            except (OSError, IndexError):
                pass
        try:
            while _os.waitpid(-1, _os.WNOHANG)[0]:
                pass
        except ChildProcessError:
            pass
        if not _others:
            return
        _time.sleep(0.01)
'''
_NO_KILL = "def _leo_kill_others():\n    pass\n"


def probe_source(judge: Judge, cases: list, poison: tuple[str, ...] = (), kill_others: bool = False) -> tuple[str, str]:
    """(kernel code of one probe, its nonce). The code calls ``judge.function`` on ``cases``.

    ``poison``: names of the library's twins of this exercise. While the probe calls the
    student's function, every function of the ``leo_tutorial`` modules the kernel has loaded
    that has one of these names -- and every other function object with the same code, such
    as a copy -- runs a stub instead that records the call and raises, and a profile hook
    records any other run of a twin's code (a function re-made from the library's file during
    the call); the reply then names the twin (``"twin"``) and :func:`verdict` scores 0. So
    the route the notebook took to the library's answer (``operator.attrgetter`` with a built
    name, a pickled global, ``pydoc.locate``, a module it wrote, ...) does not matter; the
    given code, which ran before, is not affected, and the real functions are back after
    each call. All of this runs in the student's kernel: a notebook that sabotages the probe
    itself there is the static check's to refuse (:mod:`leo_tutorial.course.twins`).

    ``kill_others`` (only in the sandbox, with its own PID namespace): before each call, once the
    twins are poisoned, every other process there is killed, so none forked earlier (holding the
    real twins) answers; a new one imports stubs (:mod:`leo_tutorial.course.twin_stubs`).
    """
    nonce = secrets.token_hex(8)
    payload = json.dumps(encode([list(_normalise(c)) for c in cases]))
    adapt = judge.adapt or "lambda fn: fn"
    if judge.adapt:
        adapt = f"lambda fn: ({judge.adapt})"
    body = f'''
def _leo_probe_{nonce}():
    import copy as _copy, json as _json
{textwrap.indent(CODEC, "    ")}
    from IPython import get_ipython as _gi
    from IPython.display import display as _display
    _out = {{"nonce": {nonce!r}, "results": []}}
    _ns = _gi().user_ns
    _fn = _ns.get({judge.function!r})
    if {judge.function!r} not in _ns or not ({judge.value!r} or callable(_fn)):
        _out["missing"] = {judge.function!r}
    else:
{textwrap.indent(textwrap.dedent(judge.prelude), "        ")}
        _fn = ({adapt})(_fn)
        _leo_names = {tuple(poison)!r}
        _leo_swaps = []
        def _leo_probe_poisoned():
            pass
        if _leo_names:
{textwrap.indent(_POISON, "            ")}
{textwrap.indent(_KILL_OTHERS if kill_others else _NO_KILL, "            ")}
        for _args, _kwargs in _leo_decode(_json.loads({payload!r})):
            _before = _copy.deepcopy((_args, _kwargs)) if {judge.inputs_unchanged!r} else None
            for _leo_f, _leo_real, _leo_stub in _leo_swaps:
                _leo_f.__code__ = _leo_stub
            if _leo_names:
                _leo_kill_others()
                import sys as _leo_sys, threading as _leo_threading
                _leo_sys.setprofile(_leo_watch)
                _leo_threading.setprofile(_leo_watch)
            try:
                _res = {{"out": _leo_encode(_fn(*_args, **_kwargs))}}
                if _before is not None:
                    _res["inputs_after"] = _leo_encode(list(_args) + [_kwargs])
            except NotImplementedError:
                _res = {{"error": "NotImplementedError"}}
            except BaseException as _exc:
                _res = {{"error": f"{{type(_exc).__name__}}: {{str(_exc)[:200]}}"}}
            finally:
                if _leo_names:
                    _leo_sys.setprofile(None)
                    _leo_threading.setprofile(None)
                for _leo_f, _leo_real, _leo_stub in _leo_swaps:
                    _leo_f.__code__ = _leo_real
            _out["results"].append(_res)
        if _leo_names:
            import builtins as _leo_b
            _reached = _leo_b.__dict__.pop("_leo_twin_reached", None)
            if not isinstance(_reached, list) or _reached:
                _out["twin"] = str((_reached or [_leo_names[0]])[0])
    _display({{{MIME!r}: _out}}, raw=True)
_leo_probe_{nonce}()
del _leo_probe_{nonce}
'''
    return body, nonce


def _fmt(value) -> str:
    from leo_tutorial.checks._core import _fmt as fmt

    return fmt(value, 160)


def _fmt_call(name: str, args: tuple, kwargs: dict) -> str:
    parts = [_fmt(a) for a in args] + [f"{k}={_fmt(v)}" for k, v in kwargs.items()]
    return f"{name}({', '.join(parts)})"[:400]


def verdict(judge: Judge, cases: list, reply: dict | None, nonce: str) -> tuple[bool, str]:
    """(passed, reason) for one probe's ``reply`` (the decoded display data, or None)."""
    from leo_tutorial.checks._core import _mismatch

    if not isinstance(reply, dict) or reply.get("nonce") != nonce:
        return False, "hidden test: no answer from the notebook (the probe did not run or its output was replaced)"
    if reply.get("missing"):
        what = "variable" if judge.value else "function"
        return False, f"hidden test: no {what} named {judge.function} in the notebook"
    if reply.get("twin"):
        return False, (f"hidden test: {judge.function} called the library's own {str(reply['twin'])[:80]}: "
                       "write it yourself")
    results = reply.get("results")
    if not isinstance(results, list) or len(results) != len(cases):
        return False, "hidden test: wrong number of answers"
    wrong = []
    for case, res in zip(cases, results):
        args, kwargs = _normalise(case)
        shown = _fmt_call(judge.function, args, kwargs)
        import copy

        expected = judge.reference(*copy.deepcopy(args), **copy.deepcopy(kwargs))
        if not isinstance(res, dict):
            wrong.append("an answer that is not a value")
            continue
        if "error" in res:
            if str(res["error"]) == "NotImplementedError":
                return False, "not done yet (NotImplementedError)"
            wrong.append(f"{shown} raised {str(res['error'])[:200]}")
            continue
        try:
            got = decode(res.get("out"))
        except Exception as exc:  # noqa: BLE001 - a malformed answer is a wrong answer
            wrong.append(f"an answer the grader cannot read ({type(exc).__name__})")
            continue
        why = judge.compare(got, expected) if judge.compare else _mismatch(got, expected, judge.rtol, judge.atol)
        if why:
            wrong.append(f"{shown}: {why}; expected {_fmt(expected)}, got {_fmt(got)}")
            continue
        if judge.inputs_unchanged:
            try:
                after = decode(res.get("inputs_after"))
            except Exception:  # noqa: BLE001
                after = None
            if _mismatch(after, list(args) + [kwargs], 0, 0):
                wrong.append(f"{shown} changed the arguments it was given (return new values instead)")
    if wrong:
        return False, f"hidden test: {len(wrong)} of {len(cases)} grader-chosen inputs wrong, e.g. {wrong[0]}"
    return True, ""
