"""The exercise-check framework: friendly checks for students, strict ones for graders.

Every exercise in a course notebook is followed by a cell that calls a check, e.g.
``checks.nb01.check_pixel_to_world(pixel_to_world)``. A check tells the student, in plain
words, what is right, what is wrong (the *smallest* failing example, input / expected / got)
and "not done yet" while their function still raises ``NotImplementedError`` -- without a
traceback and without ever printing the reference solution's code. It returns a
:class:`CheckResult`. In a notebook it raises nothing for student mistakes; with
``strict=True``, or when the environment variable ``LEO_CHECKS_STRICT=1`` is set (the batch
grader ``leo grade`` sets it), a failure raises ``AssertionError`` and "not done yet" raises
``NotImplementedError``, so the graded cell errors and loses its points.

Writing a check module (``leo_tutorial/checks/nbNN.py``)::

    from leo_tutorial.checks._core import check, compare_on_table, for_all, expect

    # expected values of fixed cases, computed once with the grader-only reference
    # (solutions/judges.py): a reference implementation shipped here could be imported by a
    # student as their answer
    P2W = [((0, 0), (-40.0, -40.0)), ((1, 0), (-39.5, -40.0)), ((159, 80), (39.5, 0.0))]

    @check(points=2)
    def check_pixel_to_world(pixel_to_world):
        \"\"\"pixel_to_world(u, v) -> (x, y) in metres.\"\"\"
        compare_on_table(pixel_to_world, P2W, atol=1e-9)
        for_all(pixel_to_world, [(3, 4)], lambda args, out: len(out) == 2,
                "returns exactly two numbers (x, y)")
        return "all pixels land where they should"   # optional extra praise

The grader (``leo grade``) does not rely on these checks alone: its judges call the
student's functions on inputs drawn at grading time and compare with the references in its
own process (:mod:`leo_tutorial.course.judge`).

What an exercise's function may return follows one rule, the course's value rule (notebook 00 states it;
:data:`VALUE_KINDS`): a single number or flag is a Python ``int``, ``float`` or ``bool``, a fixed group of
numbers a tuple, a list or a 1-d NumPy array. Checks and the grader's judges ask :func:`value_problem` and
:func:`sequence_problem`, so that they accept and refuse the same values, with the same words.

Inside a check body, signal a student mistake by raising :class:`CheckFailure` (or use the
helpers :func:`fail`, :func:`expect`, :func:`expect_close`, :func:`compare_on_cases`,
:func:`for_all`, :func:`call`, which do); call the student's function through those helpers
so that an exception in *their* code becomes a message instead of a traceback. Any other
exception escaping the body is a bug in the check itself and is raised as usual.
"""
from __future__ import annotations

import copy
import functools
import inspect
import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

#: Environment variable that turns every check strict (set by ``leo grade``).
STRICT_ENV = "LEO_CHECKS_STRICT"

__all__ = [
    "STRICT_ENV",
    "CheckFailure",
    "CheckResult",
    "call",
    "check",
    "compare_on_cases",
    "compare_on_table",
    "expect",
    "expect_close",
    "fail",
    "for_all",
    "is_strict",
    "sequence_problem",
    "type_name",
    "value_problem",
]


class CheckFailure(Exception):
    """A student mistake found by a check; its message is shown to the student as is."""


def fail(message: str) -> None:
    """Stop the check and report ``message`` as what is wrong."""
    raise CheckFailure(message)


def expect(condition: Any, message: str) -> None:
    """Report ``message`` as what is wrong unless ``condition`` is true."""
    if not condition:
        raise CheckFailure(message)


def is_strict(strict: bool | None = None) -> bool:
    """Whether a check should raise: ``strict`` if given, else ``$LEO_CHECKS_STRICT``."""
    if strict is not None:
        return bool(strict)
    return os.environ.get(STRICT_ENV, "").strip().lower() in {"1", "true", "yes", "on"}


@dataclass
class CheckResult:
    """The outcome of one check: ``points`` out of ``max_points`` and the message shown."""

    name: str
    passed: bool
    points: float
    max_points: float
    message: str
    not_done: bool = field(default=False, repr=False)

    def __bool__(self) -> bool:
        return self.passed

    def _ipython_display_(self) -> None:
        # The message was already printed by the check; showing the dataclass repr as the
        # cell's value as well would only repeat it in a less friendly form.
        return None


class _NotDone(Exception):
    """Internal: the student's function raised NotImplementedError."""


# --------------------------------------------------------------------------- formatting
def _fmt(value: Any, limit: int = 300) -> str:
    """A short, readable rendering of a value (arrays summarised, long text cut)."""
    try:
        import numpy as np

        if isinstance(value, np.ndarray):
            body = np.array2string(value, threshold=20, edgeitems=3, precision=6)
            text = f"array(shape={value.shape}, dtype={value.dtype}) {body}"
        elif isinstance(value, np.generic):
            text = repr(value.item())
        else:
            text = repr(value)
    except ImportError:  # pragma: no cover - numpy is a dependency
        text = repr(value)
    text = " ".join(text.split()) if "\n" in text else text
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _fn_name(fn: Callable) -> str:
    return getattr(fn, "__name__", None) or type(fn).__name__


def _normalise_case(case: Any) -> tuple[tuple, dict]:
    """A case is a tuple of positional args, a dict of keyword args, or one single argument."""
    if isinstance(case, tuple):
        return case, {}
    if isinstance(case, dict):
        return (), dict(case)
    return (case,), {}


def _fmt_call(fn: Callable, args: tuple, kwargs: dict) -> str:
    """``name(a=1, b=2)`` using the student's parameter names where they can be bound."""
    try:
        bound = inspect.signature(fn).bind(*args, **kwargs)
        parts = [f"{k}={_fmt(v, 120)}" for k, v in bound.arguments.items()]
    except (TypeError, ValueError):
        parts = [_fmt(a, 120) for a in args] + [f"{k}={_fmt(v, 120)}" for k, v in kwargs.items()]
    return f"{_fn_name(fn)}({', '.join(parts)})"


def _size(value: Any) -> float:
    """How 'big' an input is, so failures can be reported on the smallest case."""
    try:
        import numpy as np

        if isinstance(value, np.ndarray):
            magnitude = float(np.abs(value).sum()) if value.dtype.kind in "biuf" else 0.0
            return float(value.size) + magnitude * 1e-9
    except ImportError:  # pragma: no cover
        pass
    if isinstance(value, bool) or value is None:
        return 0.0
    if isinstance(value, (int, float)):
        return abs(float(value)) * 1e-9 if math.isfinite(value) else 1e-9
    if isinstance(value, (str, bytes)):
        return float(len(value))
    if isinstance(value, dict):
        return float(len(value)) + sum(_size(v) for v in value.values())
    if isinstance(value, (list, tuple, set, frozenset)):
        return float(len(value)) + sum(_size(v) for v in value)
    return 1.0


# --------------------------------------------------------------------------- the course's value rule
#: The course's one rule for the values an exercise returns, stated in notebook 00 and enforced by every
#: check and every judge through :func:`value_problem` and :func:`sequence_problem` (and by the library
#: where it takes a student's values, e.g. the camera's conversions):
#:
#: * a single number or flag is a Python ``int``, ``float`` or ``bool``, the kind the exercise names
#:   (``numpy.float64`` is a Python float: it counts). NumPy scalars (``numpy.int64``, ``numpy.float32``,
#:   ``numpy.bool``), 0-d arrays and 0-d tensors are not: convert them with ``int(...)``, ``float(...)``,
#:   ``bool(...)``. A bool is not a number, and an int is not a float;
#: * a fixed group of numbers (a point, a pixel, an action) is a tuple, a list or a 1-d NumPy array of the
#:   stated length: a tuple's or list's entries follow the first rule, an array's dtype is of the kind
#:   (an integer array for pixel indices, a float array for coordinates).
VALUE_KINDS = {"int": "an int", "float": "a float", "bool": "a bool"}
_ARRAY_KINDS = {"int": "iu", "float": "f", "bool": "b"}


def type_name(value: Any) -> str:
    """``int``, ``numpy.int64``, ``torch.Tensor``: the type of ``value`` as a student would write it."""
    kind = type(value)
    return kind.__name__ if kind.__module__ == "builtins" else f"{kind.__module__.split('.')[0]}.{kind.__name__}"


def is_python_value(value: Any, kind: str) -> bool:
    """Whether ``value`` is a Python value of ``kind`` ("int", "float" or "bool"), the rule's first part."""
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "float":
        return isinstance(value, float)
    raise ValueError(f"kind={kind!r}: use 'int', 'float' or 'bool'")


def described(value: Any) -> str:
    """How a returned value is named in a message: ``the int 1``, ``a numpy.int64``, ``a 0-d torch.Tensor``."""
    if isinstance(value, (bool, int, float)) and type(value).__module__ == "builtins":
        return f"the {type_name(value)} {value!r}"
    shape = getattr(value, "shape", None)
    if shape is not None and hasattr(value, "ndim") and not _is_numpy_scalar(value):
        return f"a {value.ndim}-d {type_name(value)}" + (f" of shape {tuple(shape)}" if value.ndim else "")
    return f"a {type_name(value)}"


def _is_numpy_scalar(value: Any) -> bool:
    try:
        import numpy as np
    except ImportError:  # pragma: no cover - numpy is a dependency
        return False
    return isinstance(value, np.generic)


def _one_number(value: Any) -> bool:
    """A NumPy scalar, or an array or tensor holding one number or flag: convertible with int / float / bool."""
    if _is_numpy_scalar(value):
        return getattr(value, "dtype", None) is not None and value.dtype.kind in "biuf"
    size = value.numel() if callable(getattr(value, "numel", None)) else getattr(value, "size", None)
    return size == 1 and str(getattr(value, "dtype", "")).split(".")[-1][:1] in "biuf"


def value_problem(value: Any, kind: str, what: str = "the result") -> str | None:
    """None when ``value`` is the Python ``kind`` the rule asks for; else what is wrong, in the student's words.

    ``what`` names the value in the message (``"'goal'"``, ``"the loss"``): ``"'goal' should be an int, a
    Python int: you returned a numpy.int64; convert it with int(...)"``.
    """
    if is_python_value(value, kind):
        return None
    head = f"{what} should be {VALUE_KINDS[kind]}, a Python {kind}"
    if isinstance(value, bool) and kind != "bool":
        return f"{head}: you returned the bool {value!r} (a bool is not a number)"
    if _one_number(value) or isinstance(value, (int, float)):
        return f"{head}: you returned {described(value)}; convert it with {kind}(...)"
    return f"{head}, got {described(value)}"


def sequence_problem(value: Any, length: int, kind: str, what: str = "the result") -> str | None:
    """None when ``value`` is ``length`` values of ``kind`` as the rule allows (a tuple or a list of Python
    values, or a 1-d NumPy array of that length with a dtype of the kind); else what is wrong, in words."""
    import numpy as np

    group = f"{length} {kind}s (a tuple, a list or a 1-d NumPy array)"
    if isinstance(value, np.ndarray):
        if value.shape != (length,):
            return f"{what} should be {group}: you returned an array of shape {value.shape}"
        if value.dtype.kind not in _ARRAY_KINDS[kind]:
            hint = " (np.floor gives floats: convert with .astype(int))" if kind == "int" and value.dtype.kind == "f" else ""
            return f"{what} should be {group}: you returned an array of dtype {value.dtype}{hint}"
        return None
    if not isinstance(value, (tuple, list)):
        return f"{what} should be {group}, got {described(value)}"
    if len(value) != length:
        return f"{what} should be {group}: you returned {len(value)} values"
    for i, entry in enumerate(value):
        why = value_problem(entry, kind, f"entry {i} of {what}")
        if why:
            return why
    return None


# --------------------------------------------------------------------------- comparison
def _mismatch(got: Any, expected: Any, rtol: float, atol: float) -> str | None:
    """None when ``got`` matches ``expected``; otherwise a short description of how not."""
    import numpy as np

    if isinstance(expected, np.ndarray) or isinstance(got, np.ndarray):
        try:
            g = np.asarray(got)
        except Exception:  # noqa: BLE001 - any unconvertible value is a mismatch
            return f"expected an array, got {type(got).__name__}"
        e = np.asarray(expected)
        if g.shape != e.shape:
            return f"expected shape {e.shape}, got shape {g.shape}"
        if e.dtype.kind in "biufc" and g.dtype.kind in "biufc":
            if not np.allclose(g, e, rtol=rtol, atol=atol, equal_nan=True):
                bad = ~np.isclose(g, e, rtol=rtol, atol=atol, equal_nan=True)
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                return f"{int(bad.sum())} of {e.size} entries differ, first at index {idx}"
            return None
        return None if np.array_equal(g, e) else "arrays differ"
    if isinstance(expected, bool) or isinstance(got, bool):
        return None if got is expected or (type(got) is bool and got == expected) else "wrong value"
    if isinstance(expected, (int, float, np.number)) and not isinstance(expected, bool):
        if not isinstance(got, (int, float, np.number)) or isinstance(got, bool):
            return f"expected a number, got {type(got).__name__}"
        if math.isnan(float(expected)) and math.isnan(float(got)):
            return None
        return None if math.isclose(float(got), float(expected), rel_tol=rtol, abs_tol=atol) else "wrong value"
    if isinstance(expected, (list, tuple)):
        if not isinstance(got, (list, tuple, np.ndarray)):
            return f"expected a {type(expected).__name__} of {len(expected)}, got {type(got).__name__}"
        if len(got) != len(expected):
            return f"expected {len(expected)} items, got {len(got)}"
        for i, (g, e) in enumerate(zip(got, expected)):
            why = _mismatch(g, e, rtol, atol)
            if why:
                return f"item {i}: {why}"
        return None
    if isinstance(expected, dict):
        if not isinstance(got, dict):
            return f"expected a dict, got {type(got).__name__}"
        if set(got) != set(expected):
            return f"expected keys {sorted(map(str, expected))}, got keys {sorted(map(str, got))}"
        for k in expected:
            why = _mismatch(got[k], expected[k], rtol, atol)
            if why:
                return f"key {k!r}: {why}"
        return None
    try:
        return None if got == expected else "wrong value"
    except Exception:  # noqa: BLE001 - objects whose == raises are simply different
        return "wrong value"


def call_on_graph(fn: Callable, *args: Any, name: str, in_place: str, **kwargs: Any) -> Any:
    """:func:`call` without copying the arguments, so that autograd's graph reaches the tensors given
    (a gradient check needs it). torch's refusal of an in-place change on them (a leaf tensor that
    requires grad) becomes the failure ``in_place``, with ``{error}`` replaced by torch's message;
    ``name``: the exercise's function name, for the other failures."""
    def on_graph():
        return fn(*args, **kwargs)

    on_graph.__name__ = name
    try:
        return call(on_graph)
    except CheckFailure as exc:
        if "leaf Variable" in str(exc) or "in-place" in str(exc):
            fail(in_place.replace("{error}", str(exc)))
        raise


def call(fn: Callable, *args: Any, **kwargs: Any) -> Any:
    """Call the student's ``fn``; an exception in their code becomes a :class:`CheckFailure`.

    ``NotImplementedError`` is passed on as "not done yet". Arguments are deep-copied so a
    function that modifies its inputs cannot corrupt the next case.
    """
    args_c, kwargs_c = copy.deepcopy(args), copy.deepcopy(kwargs)
    try:
        return fn(*args_c, **kwargs_c)
    except NotImplementedError as exc:
        raise _NotDone(_fn_name(fn)) from exc
    except CheckFailure:
        raise
    except Exception as exc:  # noqa: BLE001 - any error in student code is reported
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise CheckFailure(
            f"{_fmt_call(fn, args, kwargs)} raised {type(exc).__name__}"
            + (f": {first}" if first else "")
        ) from exc


def expect_close(got: Any, expected: Any, what: str, *, rtol: float = 1e-7, atol: float = 0.0) -> None:
    """Report that ``what`` is wrong unless ``got`` matches ``expected`` (numbers, arrays, nests)."""
    why = _mismatch(got, expected, rtol, atol)
    if why:
        raise CheckFailure(f"{what}: {why}\n  expected: {_fmt(expected)}\n  got:      {_fmt(got)}")


def compare_on_cases(
    student_fn: Callable,
    reference_fn: Callable,
    cases: Iterable[Any],
    *,
    rtol: float = 1e-7,
    atol: float = 0.0,
    compare: Callable[[Any, Any], str | None] | None = None,
) -> int:
    """Run both functions on every case; report the smallest case where they disagree.

    ``cases``: each a tuple of positional arguments, a dict of keyword arguments, or a single
    argument. Cases are tried smallest first (by the size of their inputs), so the student
    sees the simplest example that goes wrong: the call, the expected value and what they
    returned -- never the reference code. ``compare(got, expected)`` may replace the default
    tolerance comparison; it returns None for a match or a short reason. Returns the number
    of cases checked (all passed).
    """
    cases = list(cases)
    if not cases:
        raise ValueError("compare_on_cases: cases is empty; give at least one input")
    order = sorted(range(len(cases)), key=lambda i: (_size(cases[i]), i))
    failures: list[str] = []
    for i in order:
        args, kwargs = _normalise_case(cases[i])
        expected = reference_fn(*copy.deepcopy(args), **copy.deepcopy(kwargs))
        try:
            got = call(student_fn, *args, **kwargs)
        except CheckFailure as exc:
            failures.append(str(exc))
            continue
        why = compare(got, expected) if compare else _mismatch(got, expected, rtol, atol)
        if why:
            failures.append(
                f"{_fmt_call(student_fn, args, kwargs)}: {why}\n"
                f"  expected: {_fmt(expected)}\n  got:      {_fmt(got)}"
            )
    if failures:
        raise CheckFailure(f"{len(failures)} of {len(cases)} cases wrong, smallest: {failures[0]}")
    return len(cases)


def compare_on_table(student_fn: Callable, table: Iterable[tuple[Any, Any]], **options: Any) -> int:
    """:func:`compare_on_cases` against a table of ``(case, expected value)`` pairs.

    For checks whose reference implementation must not ship with the package (students
    import it): the expected values of fixed cases are stored instead, computed once from
    the grader-only reference. ``options`` are those of :func:`compare_on_cases`.
    """
    table = list(table)
    lookup = {repr(_normalise_case(case)): expected for case, expected in table}

    def expected_of(*args: Any, **kwargs: Any) -> Any:
        return copy.deepcopy(lookup[repr((args, kwargs))])

    return compare_on_cases(student_fn, expected_of, [case for case, _ in table], **options)


def for_all(
    student_fn: Callable,
    cases: Iterable[Any],
    prop: Callable[[tuple, Any], bool],
    description: str,
) -> int:
    """Check that ``prop(args, result)`` holds for the student's result on every case.

    ``description`` says the property in words ("returns a unit vector"); the smallest
    case that breaks it is reported with the value the student returned. Returns the number
    of cases checked.
    """
    cases = list(cases)
    if not cases:
        raise ValueError("for_all: cases is empty; give at least one input")
    order = sorted(range(len(cases)), key=lambda i: (_size(cases[i]), i))
    broken = []
    for i in order:
        args, kwargs = _normalise_case(cases[i])
        got = call(student_fn, *args, **kwargs)
        try:
            ok = bool(prop(args if not kwargs else (*args, kwargs), got))
        except Exception:  # noqa: BLE001 - a result the property cannot even evaluate fails it
            ok = False
        if not ok:
            broken.append(f"{_fmt_call(student_fn, args, kwargs)} returned {_fmt(got)}")
    if broken:
        raise CheckFailure(
            f"should {description}, but does not in {len(broken)} of {len(cases)} cases, "
            f"smallest: {broken[0]}"
        )
    return len(cases)


# --------------------------------------------------------------------------- the decorator
def check(points: float = 1, name: str | None = None) -> Callable[[Callable], Callable[..., CheckResult]]:
    """Turn a check body into a student-facing check worth ``points``.

    The wrapped function takes the body's arguments plus ``strict=None`` and returns a
    :class:`CheckResult` after printing its message. The body passes by returning normally
    (optionally a string of extra praise), fails by raising :class:`CheckFailure`, and
    reports "not done yet" when the student's code raises ``NotImplementedError``.
    """
    if isinstance(points, bool) or not isinstance(points, (int, float)) or points < 0:
        raise ValueError(f"check(points={points!r}): points must be a number >= 0")

    def decorate(body: Callable) -> Callable[..., CheckResult]:
        check_name = name or body.__name__

        @functools.wraps(body)
        def wrapper(*args: Any, strict: bool | None = None, **kwargs: Any) -> CheckResult:
            not_done = False
            try:
                extra = body(*args, **kwargs)
            except (_NotDone, NotImplementedError) as exc:
                fn = str(exc) if isinstance(exc, _NotDone) else "your code"
                fn_text = f"`{fn}`" if isinstance(exc, _NotDone) else fn
                message = (
                    f"[not done yet] {check_name}: {fn_text} still raises NotImplementedError.\n"
                    "  Replace `raise NotImplementedError()` with your code, run that cell, "
                    "then run this one again."
                )
                result = CheckResult(check_name, False, 0, points, message, not_done=True)
                not_done = True
            except CheckFailure as exc:
                message = f"[not right yet] {check_name}: {exc}"
                result = CheckResult(check_name, False, 0, points, message)
            else:
                praise = f" -- {extra}" if isinstance(extra, str) and extra else ""
                message = f"[passed] {check_name}: right{praise} ({_pts(points)}/{_pts(points)} points)"
                result = CheckResult(check_name, True, points, points, message)
            print(result.message)
            if not result.passed and is_strict(strict):
                if not_done:
                    raise NotImplementedError(f"not done yet: {check_name}")
                raise AssertionError(result.message)
            return result

        wrapper.points = points  # type: ignore[attr-defined]
        wrapper.check_name = check_name  # type: ignore[attr-defined]
        return wrapper

    return decorate


def _pts(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"
