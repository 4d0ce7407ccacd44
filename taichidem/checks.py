"""Argument checks with one message format, for every public entry point.

Every failed check raises with the message::

    <object>: <field>=<value> [<unit>] <what is allowed>[ (did you mean '<name>'?)]

for example ``Material 'steel': density=-1.0 [kg/m^3] must be > 0`` or
``Scene.add_particles: radii has shape (3,) [m]; must have shape (5,) (one per position)``. ``object``
names the thing being built (``"Material 'steel'"``, ``"WallCylinder"``, ``"Scene.add_particles"``),
``field`` the argument, ``unit`` its SI unit (``"-"`` for a dimensionless number, ``"count"`` for an
integer count). Numbers that fail raise ``ValueError`` (``TypeError`` when the value is not a number at
all: :class:`ArgumentTypeError`, which is both); unknown names raise ``KeyError`` or ``ValueError`` as the caller asks, with a "did you mean"
suggestion when a known name is close.

The checks run on the host before any kernel is compiled. Each returns the checked value converted to
its canonical type (``float``, ``int``, ``numpy.ndarray`` of float64), so a caller writes
``self.radius = checks.number("WallCylinder", "radius", radius, "m", lo=0, lo_open=True)``.
"""
from __future__ import annotations

import difflib
import functools
import math
import warnings
from typing import Iterable, Sequence

import numpy as np

__all__ = ["ArgumentTypeError", "message", "fail", "suggest", "number", "integer", "vector", "array", "choice", "name",
           "booleans", "deprecated_alias"]


class ArgumentTypeError(TypeError, ValueError):
    """A value of the wrong kind (not a number, not an integer): both a ``TypeError`` and a
    ``ValueError``, so callers that catch either see it."""


def _show(value) -> str:
    if isinstance(value, np.ndarray):
        return repr(value.tolist()) if value.size <= 12 else f"<array of shape {value.shape}>"
    return repr(value)


def message(obj: str, field: str, value, unit: str | None, allowed: str, *, hint: str = "") -> str:
    """The one message format: ``"<obj>: <field>=<value> [<unit>] <allowed><hint>"``.

    ``unit`` None leaves the bracket out (names, flags). ``allowed`` is the rule the value broke, said
    positively ("must be > 0", "must be one of ['a', 'b']")."""
    u = f" [{unit}]" if unit else ""
    return f"{obj}: {field}={_show(value)}{u} {allowed}{hint}"


def fail(obj: str, field: str, value, unit: str | None, allowed: str, *, exc=ValueError, hint: str = ""):
    """Raise ``exc`` with :func:`message`."""
    raise exc(message(obj, field, value, unit, allowed, hint=hint))


def suggest(value, options: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``options`` to ``value``, or ``""``."""
    near = difflib.get_close_matches(str(value), [str(o) for o in options], n=1)
    return f" (did you mean {near[0]!r}?)" if near else ""


def _bounds_text(lo, hi, lo_open, hi_open) -> str:
    lo, hi = (b if b is None or not isinstance(b, float) or not b.is_integer() else int(b) for b in (lo, hi))
    if lo is not None and hi is not None:
        return f"must lie in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
    if lo is not None:
        return f"must be {'>' if lo_open else '>='} {lo}"
    return f"must be {'<' if hi_open else '<='} {hi}"


def number(obj: str, field: str, value, unit: str, *, lo=None, hi=None, lo_open: bool = False,
           hi_open: bool = False, allow_inf: bool = False, allow_none: bool = False):
    """``value`` as a float in the given bounds (``lo``/``hi`` inclusive unless ``*_open``), finite unless
    ``allow_inf``; None returned as None with ``allow_none``, otherwise "is required"."""
    if value is None:
        if allow_none:
            return None
        fail(obj, field, value, unit, "is required")
    if isinstance(value, bool):
        fail(obj, field, value, unit, "must be a number, not a boolean", exc=ArgumentTypeError)
    try:
        v = float(value)
    except (TypeError, ValueError):
        fail(obj, field, value, unit, "must be a number", exc=ArgumentTypeError)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        b = "" if lo is None and hi is None else _bounds_text(lo, hi, lo_open, hi_open)
        fail(obj, field, v, unit, "must be finite" + (" and " + (b[8:] if b.startswith("must be ") else b[5:])
                                                      if b else ""))
    if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and (v > hi or (hi_open and v == hi))):
        fail(obj, field, v, unit, _bounds_text(lo, hi, lo_open, hi_open))
    return v


def integer(obj: str, field: str, value, *, lo=None, hi=None, unit: str = "count") -> int:
    """``value`` as an int in ``[lo, hi]`` (a bool or a float is refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        fail(obj, field, value, unit, "must be an integer" + ("" if lo is None else f" >= {lo}"),
             exc=ArgumentTypeError)
    v = int(value)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        fail(obj, field, v, unit, _bounds_text(lo, hi, False, False))
    return v


def vector(obj: str, field: str, value, unit: str, *, n: int = 3, allow_inf: bool = False,
           nonzero: bool = False) -> np.ndarray:
    """``value`` as a float64 array of ``n`` finite numbers (``allow_inf``: ±inf allowed);
    ``nonzero``: not all zero (a direction)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        fail(obj, field, value, unit, f"must be {n} numbers")
    if a.shape != (n,):
        fail(obj, field, value, unit, f"must be {n} numbers (shape ({n},)), got shape {a.shape}")
    if np.isnan(a).any() or (not allow_inf and not np.isfinite(a).all()):
        fail(obj, field, a, unit, "must be finite")
    if nonzero and not np.any(a):
        fail(obj, field, a, unit, "must be a non-zero vector")
    return a


def array(obj: str, field: str, value, unit: str, *, shape: Sequence, finite: bool = True,
          why: str = "") -> np.ndarray:
    """``value`` as a float64 array of ``shape`` (``None`` entries match any length); ``why`` says
    where an expected length comes from ("one per position")."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        fail(obj, field, value, unit, "must be an array of numbers")
    want = tuple(shape)
    ok = a.ndim == len(want) and all(w is None or w == s for w, s in zip(want, a.shape))
    if not ok:
        txt = "(" + ", ".join("N" if w is None else str(w) for w in want) + ("," if len(want) == 1 else "") + ")"
        raise ValueError(f"{obj}: {field} has shape {a.shape}" + (f" [{unit}]" if unit else "")
                         + f"; must have shape {txt}" + (f" ({why})" if why else ""))
    if finite and not np.isfinite(a).all():
        k = np.argwhere(~np.isfinite(a))[0]
        idx = ", ".join(str(int(i)) for i in k)
        fail(obj, f"{field}[{idx}]", float(a[tuple(k)]), unit, "must be finite")
    return a


def choice(obj: str, field: str, value, choices: Sequence, *, exc=ValueError):
    """``value`` if it is one of ``choices``, else an error listing them (with "did you mean")."""
    if value in choices:
        return value
    hint = suggest(value, choices) if isinstance(value, str) else ""
    fail(obj, field, value, None, f"must be one of {list(choices)}", exc=exc, hint=hint)


def name(obj: str, field: str, value, known: Iterable[str], *, what: str = "name", exc=KeyError):
    """``value`` if it is a known name, else ``exc`` "is not a known <what>; known: [...]" with a
    "did you mean" suggestion."""
    known = list(known)
    if value in known:
        return value
    hint = suggest(value, known) if isinstance(value, str) else ""
    fail(obj, field, value, None, f"is not a known {what}; known: {sorted(known)}", exc=exc, hint=hint)


def booleans(obj: str, field: str, value, n: int = 3) -> tuple:
    """``value`` as a tuple of ``n`` booleans (numpy bools and 0/1 ints accepted)."""
    try:
        t = tuple(value)
    except TypeError:
        fail(obj, field, value, None, f"must be {n} booleans")
    if len(t) != n or not all(isinstance(b, (bool, np.bool_)) or b in (0, 1) for b in t):
        fail(obj, field, value, None, f"must be {n} booleans")
    return tuple(bool(b) for b in t)


def deprecated_alias(new, old_name: str):
    """A function that warns (``DeprecationWarning``, naming ``new``) and calls ``new``: keeps an old
    public name working after a rename."""
    @functools.wraps(new)
    def alias(*args, **kwargs):
        warnings.warn(f"{old_name}() is deprecated; use {new.__name__}() (same arguments)",
                      DeprecationWarning, stacklevel=2)
        return new(*args, **kwargs)
    alias.__name__ = old_name
    alias.__qualname__ = old_name
    alias.__doc__ = f"Deprecated name of :func:`{new.__name__}` (warns)."
    alias.__wrapped__ = new
    return alias
