"""Checks of user input shared by every layer: one wording for each kind of bad value.

Each check returns the value converted (a float, an int, a float array or a
tuple) or raises a one-line :class:`ValueError` that names the argument, shows
the bad value and states what is allowed. The plant parameters
(:mod:`ztt_env.params`), the references (:mod:`ztt_env.references`), the
metrics (:mod:`ztt_env.metrics`), the controllers
(:mod:`ztt_env.loop.controller`) and their gains (:mod:`baselines.base`) all
validate through these, so the same mistake reads the same everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = [
    "check_choice",
    "check_finite",
    "check_index",
    "check_int",
    "check_keys",
    "check_number",
    "check_per_axis",
    "check_range",
    "check_same_shape",
    "check_vector",
    "fmt",
]


def fmt(value: Any) -> str:
    """Return the repr of a user value for a message (numpy values shown as plain Python)."""
    if isinstance(value, (np.ndarray, np.generic)):
        return repr(value.tolist())
    return repr(value)


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    """Describe the allowed interval: ``> 0``, ``>= 0`` or ``in (0, 0.01]``."""
    if hi == math.inf and lo == -math.inf:
        return ""
    if hi == math.inf and not hi_open:
        hi_open = True
    if hi == math.inf:
        return f"{'>' if lo_open else '>='} {lo:g}"
    lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
    return f"in {lb}{lo:g}, {hi:g}{rb}"


def _where(lo: float, hi: float, lo_open: bool, hi_open: bool, unit: str) -> str:
    """Return the interval and unit as a message tail (leading space), or ``""``."""
    where = _interval(lo, hi, lo_open, hi_open)
    return (f" {where}" if where else "") + (f" [{unit}]" if unit else "")


def check_range(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf, *,
                lo_open: bool = False, hi_open: bool = False, unit: str = "") -> np.ndarray:
    """Check that every element of ``value`` is finite and inside an interval.

    Parameters
    ----------
    name : str
        Argument name for the message.
    value : array_like
        A number or an array of numbers.
    lo, hi : float
        Interval bounds (``±inf`` for none).
    lo_open, hi_open : bool
        Exclude the bound itself.
    unit : str
        Unit appended to the message (e.g. ``"s"``).

    Returns
    -------
    numpy.ndarray
        ``value`` as a float array (0-d for a number).

    Raises
    ------
    ValueError
        ``"<name>=<value> must be finite and <interval> [unit]"``.
    """
    where = _where(lo, hi, lo_open, hi_open, unit)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={fmt(value)} must be a finite number{where}") from None
    below = arr <= lo if lo_open else arr < lo
    above = arr >= hi if hi_open else arr > hi
    if not np.all(np.isfinite(arr)) or np.any(below) or np.any(above):
        kind = "a finite number" if arr.ndim == 0 else ("finite and" if where else "finite")
        raise ValueError(f"{name}={fmt(value)} must be {kind}{where}")
    return arr


def check_number(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf, *,
                 lo_open: bool = False, hi_open: bool = False, unit: str = "") -> float:
    """Check one finite real number inside an interval (see :func:`check_range`).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If ``value`` is not a real number (a bool is not), not finite or out
        of the interval.
    """
    arr = np.asarray(value) if not isinstance(value, (str, bytes, bool, np.bool_)) else None
    if arr is None or arr.ndim != 0 or not np.issubdtype(arr.dtype, np.number) \
            or np.iscomplexobj(arr):
        raise ValueError(f"{name}={fmt(value)} must be a finite number"
                         f"{_where(lo, hi, lo_open, hi_open, unit)}")
    return float(check_range(name, value, lo, hi, lo_open=lo_open, hi_open=hi_open, unit=unit))


def check_int(name: str, value: Any, lo: int | None = None, hi: int | None = None) -> int:
    """Check an integer (Python or numpy; not a bool, not a float) in ``[lo, hi]``.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        ``"<name>=<value> must be an integer >= lo"`` (or ``in [lo, hi]``).
    """
    if lo is not None and hi is not None:
        where = f" in [{lo}, {hi}]"
    elif lo is not None:
        where = f" >= {lo}"
    elif hi is not None:
        where = f" <= {hi}"
    else:
        where = ""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{name}={fmt(value)} must be an integer{where}")
    return int(value)


def check_index(name: str, value: Any, n: int) -> int:
    """Check a start index into a series of ``n`` samples (``0 <= value < n``).

    Raises
    ------
    ValueError
        ``"<name>=<value> is out of range; allowed [0, n-1] ..."``, or if
        ``value`` is not an integer.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={fmt(value)} must be an integer in [0, {n - 1}]")
    s = int(value)
    if not 0 <= s < n:
        raise ValueError(f"{name}={s} is out of range; allowed [0, {n - 1}] "
                         f"for a series of {n} samples")
    return s


def check_finite(name: str, a: np.ndarray) -> np.ndarray:
    """Check that an array holds no NaN or inf; return it.

    Raises
    ------
    ValueError
        ``"<name> contains <k> non-finite value(s) ..."``.
    """
    if not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        raise ValueError(f"{name} contains {bad} non-finite value(s) (NaN or inf); "
                         "all values must be finite")
    return a


def check_vector(name: str, value: Any, shape: tuple[int, ...] = (3,), *,
                 positive: bool = False, what: str = "") -> np.ndarray:
    """Check a finite float array of a given shape, optionally ``> 0`` everywhere.

    Parameters
    ----------
    name : str
        Argument name.
    value : array_like
        The array.
    shape : tuple of int
        Required shape.
    positive : bool
        Require every element ``> 0``.
    what : str
        Description of the elements for the message, e.g.
        ``"(Z [m], theta_x [rad], theta_y [rad])"``.

    Returns
    -------
    numpy.ndarray
        A new float array of ``shape``.

    Raises
    ------
    ValueError
        Naming the bad shape or values.
    """
    tail = f" {what}" if what else ""
    req = "finite and > 0 on every axis" if positive else "finite"
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={fmt(value)} must be {shape} numbers, {req}{tail}") from None
    if arr.shape != shape:
        raise ValueError(f"{name}={fmt(value)} must have shape {shape}{tail}, got shape "
                         f"{arr.shape}")
    if not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0.0)):
        raise ValueError(f"{name}={fmt(value)} must be {req}{tail}")
    return arr


def check_per_axis(name: str, value: Any, *, strictly_positive: bool = True) -> tuple[float, ...]:
    """Check a per-axis value given as one float (all axes) or 3 floats; return a 3-tuple.

    Raises
    ------
    ValueError
        If the value has the wrong shape, is not finite, or is not ``> 0``
        (``>= 0`` when not ``strictly_positive``).
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.full(1, np.nan)
    if arr.ndim == 0:
        arr = np.repeat(arr, 3)
    sign = "> 0" if strictly_positive else ">= 0"
    if arr.shape != (3,):
        raise ValueError(f"{name}={fmt(value)} must be a float or 3 per-axis floats")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0 if strictly_positive else arr < 0.0):
        raise ValueError(f"{name}={fmt(value)} must be finite and {sign}")
    return tuple(float(x) for x in arr)


def check_choice(name: str, value: Any, choices: Iterable[Any]) -> Any:
    """Check that ``value`` is one of ``choices``; return it.

    Raises
    ------
    ValueError
        ``"unknown <name> <value>; allowed: <choices>"``.
    """
    allowed = list(choices)
    if value not in allowed:
        raise ValueError(f"unknown {name} {fmt(value)}; allowed: "
                         f"{', '.join(str(c) for c in allowed)}")
    return value


def check_keys(keys: Iterable[str], allowed: Iterable[str], what: str, where: str = "") -> None:
    """Check that every key is allowed (keyword arguments, dict fields, options).

    Parameters
    ----------
    keys, allowed : iterable of str
        The keys given and the keys accepted.
    what : str
        What the keys are, e.g. ``"StageParams field(s)"``.
    where : str
        Text after the list, e.g. ``" for reference 'star'"``.

    Raises
    ------
    ValueError
        ``"unknown <what> ['x', 'y']<where>; allowed: [...]"``.
    """
    allowed = sorted(allowed)
    unknown = sorted(set(keys) - set(allowed))
    if unknown:
        raise ValueError(f"unknown {what} {unknown}{where}; allowed: {allowed}")


def check_same_shape(arrays: Mapping[str, np.ndarray]) -> None:
    """Check that named arrays share one shape.

    Raises
    ------
    ValueError
        ``"mismatched shapes: a (n, 3), b (m, 3); all must be equal"``.
    """
    shapes = {name: a.shape for name, a in arrays.items()}
    if len(set(shapes.values())) > 1:
        desc = ", ".join(f"{k} {v}" for k, v in shapes.items())
        raise ValueError(f"mismatched shapes: {desc}; all must be equal")
