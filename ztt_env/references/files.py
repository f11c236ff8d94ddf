"""User trajectories: :func:`from_array`, :func:`from_csv`, and :func:`load_reference`.

:func:`load_reference` takes a shape name or a CSV path.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from ztt_env.paper import AXES
from ztt_env.params import DEFAULT_DT
from ztt_env.references.container import REFERENCE_NAMES, Reference
from ztt_env.references.shapes import make_reference
from ztt_env.references.timing import _assemble
from ztt_env.validation import check_keys, check_number

__all__ = ["from_array", "from_csv", "load_reference"]

_CSV_COLUMNS = ("t", "Z_um", "theta_x_urad", "theta_y_urad")


def from_array(pos: ArrayLike, *, dt: float | None = None, t: ArrayLike | None = None,
               name: str = "user", dt_out: float = DEFAULT_DT, lead_in: float = 0.5,
               dwell: float = 0.2) -> Reference:
    """Build a reference from a user trajectory, resampled with a C2 cubic spline.

    Parameters
    ----------
    pos : array_like
        User pose samples, shape (n, 3), [m, rad, rad] (Z, θx, θy); n >= 4.
    dt : float, optional
        Sample period of ``pos`` [s]. Give exactly one of ``dt`` and ``t``.
    t : array_like, optional
        Sample times of ``pos`` [s], shape (n,), strictly increasing.
    name : str, optional
        Name of the reference; default ``"user"``.
    dt_out : float, optional
        Sample period of the result [s]; default 1e-4.
    lead_in, dwell : float, optional
        Lead-in and dwell durations [s] as in :func:`make_reference`.

    Returns
    -------
    Reference
        ``scipy.interpolate.CubicSpline`` (clamped: zero velocity at both
        ends, so the path starts and ends at rest) evaluated on
        ``t[0] + k dt_out`` up to ``t[-1]``, with its analytic first and second
        derivatives, after the lead-in and dwell. Data that do not start and
        end at rest are bent near the ends; data with a non-zero acceleration
        there give an acceleration step at the start of the path proper.

    Raises
    ------
    ValueError
        On a wrong shape, a non-finite value (the row is named), non-increasing
        times, fewer than 4 samples, a bad ``dt``/``dt_out``, or a trajectory
        that drives a probe out of its range.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name={name!r} must be a non-empty string")
    try:
        p = np.asarray(pos, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"pos must be a numeric array of shape (n, 3): {exc}") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"pos must have shape (n, 3) (Z [m], theta_x [rad], theta_y [rad]), "
                         f"got shape {p.shape}")
    if p.shape[0] < 4:
        raise ValueError(f"pos needs at least 4 samples for a cubic spline, got {p.shape[0]}")
    bad = np.argwhere(~np.isfinite(p))
    if bad.size:
        r, c = bad[0]
        raise ValueError(f"pos has a non-finite value {float(p[r, c])!r} at row {r} "
                         f"(column {AXES[c]})")
    dt_out = check_number("dt_out", dt_out, 0.0, lo_open=True)
    if (dt is None) == (t is None):
        raise ValueError("give exactly one of dt (sample period [s]) and t (sample times [s]); "
                         f"got dt={dt!r} and t={'None' if t is None else 'an array'}")
    if dt is not None:
        tt = np.arange(p.shape[0]) * check_number("dt", dt, 0.0, lo_open=True)
    else:
        try:
            tt = np.asarray(t, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"t must be a numeric array of shape (n,): {exc}") from None
        if tt.shape != (p.shape[0],):
            raise ValueError(f"t must have shape ({p.shape[0]},) to match pos, got {tt.shape}")
        bad_t = np.flatnonzero(~np.isfinite(tt))
        if bad_t.size:
            raise ValueError(f"t has a non-finite value {float(tt[bad_t[0]])!r} at row "
                             f"{bad_t[0]}")
        steps = np.diff(tt)
        if np.any(steps <= 0.0):
            i = int(np.flatnonzero(steps <= 0.0)[0]) + 1
            raise ValueError(f"t must be strictly increasing; t[{i}]={float(tt[i])!r} <= "
                             f"t[{i - 1}]={float(tt[i - 1])!r}")
    spline = CubicSpline(tt, p, axis=0, bc_type="clamped")
    n_out = int(math.floor((tt[-1] - tt[0]) / dt_out + 1e-9)) + 1
    if n_out < 3:
        raise ValueError(f"the trajectory spans {float(tt[-1] - tt[0])!r} s, too short for "
                         f"dt_out={dt_out!r} s")
    grid = tt[0] + np.arange(n_out) * dt_out
    info = {"name": name, "source": "array", "duration": (n_out - 1) * dt_out,
            "t0": float(tt[0]), "n_samples_in": int(p.shape[0]),
            "amplitude": np.max(np.abs(p), axis=0).tolist(), "seed": None, "options": {}}
    lead_in = check_number("lead_in", lead_in, 0.0, unit="s")
    dwell = check_number("dwell", dwell, 0.0, unit="s")
    return _assemble(name, dt_out, spline(grid), spline(grid, 1), spline(grid, 2), lead_in,
                     dwell, info)


def _parse_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _check_header(path: Path, lineno: int, cells: list[str]) -> None:
    names = [c.lower() for c in cells]
    if names[0] == "t_s":
        names[0] = "t"
    if names != [c.lower() for c in _CSV_COLUMNS]:
        raise ValueError(f"{path}, line {lineno}: header {cells} does not match the expected "
                         f"columns {list(_CSV_COLUMNS)} (t [s], Z [µm], theta [µrad])")


def from_csv(path: str | Path, *, dt_out: float = DEFAULT_DT, lead_in: float = 0.5,
             dwell: float = 0.2) -> Reference:
    """Load a user trajectory from a CSV file (see :func:`from_array`).

    Parameters
    ----------
    path : str or pathlib.Path
        Comma-separated file with the columns ``t`` [s], ``Z_um`` [µm],
        ``theta_x_urad`` [µrad], ``theta_y_urad`` [µrad]. An optional first
        line naming these columns is checked; blank lines and lines starting
        with ``#`` are skipped.
    dt_out : float, optional
        Sample period of the result [s]; default 1e-4.
    lead_in, dwell : float, optional
        Lead-in and dwell durations [s].

    Returns
    -------
    Reference
        Named after the file stem, pose converted to SI.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        On a wrong column count or non-numeric cell (the line is named), a
        header with other column names, a non-finite value, and the
        :func:`from_array` errors.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"reference CSV file not found: {path}")
    rows: list[list[float]] = []
    first_content = True
    with path.open(newline="", encoding="utf-8") as fh:
        for lineno, raw in enumerate(csv.reader(fh), start=1):
            cells = [c.strip() for c in raw]
            if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
                continue
            if len(cells) != len(_CSV_COLUMNS):
                raise ValueError(f"{path}, line {lineno}: expected {len(_CSV_COLUMNS)} columns "
                                 f"({', '.join(_CSV_COLUMNS)}), got {len(cells)}")
            values = [_parse_float(text) for text in cells]
            if first_content and all(v is None for v in values):
                _check_header(path, lineno, cells)
                first_content = False
                continue
            first_content = False
            for col, text, v in zip(_CSV_COLUMNS, cells, values, strict=True):
                if v is None:
                    raise ValueError(f"{path}, line {lineno}: non-numeric value {text!r} in "
                                     f"column {col}")
                if not math.isfinite(v):
                    raise ValueError(f"{path}, line {lineno}: non-finite value {text!r} in "
                                     f"column {col}")
            rows.append([float(v) for v in values if v is not None])
    data = np.array(rows, dtype=float).reshape(-1, 4)
    if data.shape[0] < 4:
        raise ValueError(f"{path}: needs at least 4 data rows for a cubic spline, "
                         f"got {data.shape[0]}")
    ref = from_array(data[:, 1:] * 1e-6, t=data[:, 0], name=path.stem, dt_out=dt_out,
                     lead_in=lead_in, dwell=dwell)
    ref.info["source"] = str(path)
    return ref


def load_reference(spec: str | Path, **kwargs: Any) -> Reference:
    """Build a reference from a name (:func:`make_reference`) or a CSV path (:func:`from_csv`).

    Parameters
    ----------
    spec : str or pathlib.Path
        A name in :data:`REFERENCE_NAMES`, or a path to a ``.csv`` file.
    **kwargs
        Passed on: :func:`make_reference` arguments for a name; ``dt_out``,
        ``lead_in``, ``dwell`` for a CSV.

    Returns
    -------
    Reference

    Raises
    ------
    ValueError
        If ``spec`` is neither a known name nor a ``.csv`` path, or on
        arguments the target function does not accept.
    FileNotFoundError
        If the CSV file does not exist.
    """
    if isinstance(spec, str) and spec in REFERENCE_NAMES:
        return make_reference(spec, **kwargs)
    path = Path(spec)
    if path.suffix.lower() != ".csv":
        raise ValueError(f"unknown reference {str(spec)!r}; allowed: "
                         f"{', '.join(REFERENCE_NAMES)} or a path to a .csv file")
    allowed = {"dt_out", "lead_in", "dwell"}
    check_keys(kwargs, allowed, "argument(s)", " for a CSV reference")
    return from_csv(path, **kwargs)
