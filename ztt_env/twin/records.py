"""The files of an identification: voltage designs and measured runs as CSV.

A design (``ztt identify --design``) has the columns ``t`` [s], ``v1``, ``v2``, ``v3``
[V]. A run (``ztt simulate``, or a recording of a real stage) adds what the probes
measured: ``Z_um`` [µm], ``theta_x_urad``, ``theta_y_urad`` [µrad] (the units of the
reference CSVs); a closed-loop run also has the reference (``ref_Z_um``, ...), and
``--true-pose`` adds the true pose (``true_Z_um``, ...), which only a simulator knows.

Voltages are what reaches the amplifier's input. The simulator's input is the
controllers' effort ``u``; the two are related by the nominal allocation of the paper's
stage, ``v = v_bias + A_nom u`` (:func:`nominal_allocation`): what a controller's software
applies on the stage. A stage whose gains differ from the paper's therefore shows it as a
``dc_gain`` other than the paper's.

Every reader check fails in one line naming the file, the row or column and what is
allowed (:func:`read_run`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ztt_env.files import write_text_atomic
from ztt_env.metrics import DISPLAY_SCALE
from ztt_env.params import StageParams
from ztt_env.plant import allocation_matrix

__all__ = ["VOLT_COLUMNS", "POSE_COLUMNS", "REF_COLUMNS", "TRUE_COLUMNS", "Record",
           "nominal_allocation", "volts_to_effort", "effort_to_volts", "write_record",
           "read_record", "MIN_SAMPLES"]

VOLT_COLUMNS: tuple[str, str, str] = ("v1", "v2", "v3")
POSE_COLUMNS: tuple[str, str, str] = ("Z_um", "theta_x_urad", "theta_y_urad")
REF_COLUMNS: tuple[str, str, str] = tuple(f"ref_{c}" for c in POSE_COLUMNS)  # type: ignore
TRUE_COLUMNS: tuple[str, str, str] = tuple(f"true_{c}" for c in POSE_COLUMNS)  # type: ignore
#: The shortest record any reader accepts [samples].
MIN_SAMPLES = 100
_GROUPS = {"volts": VOLT_COLUMNS, "pose": POSE_COLUMNS, "ref": REF_COLUMNS,
           "true_pose": TRUE_COLUMNS}


@dataclass
class Record:
    """A design or a run, in SI (voltages in V, poses in m and rad).

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Sample times [s].
    volts : numpy.ndarray, shape (n, 3)
        Amplifier inputs [V].
    pose : numpy.ndarray or None, shape (n, 3)
        Measured pose [m, rad] (None in a design).
    ref : numpy.ndarray or None, shape (n, 3)
        Reference of a closed-loop run [m, rad].
    true_pose : numpy.ndarray or None, shape (n, 3)
        True pose of a simulated run [m, rad].
    path : str
        The file it was read from or written to ("" if neither).
    """

    t: np.ndarray
    volts: np.ndarray
    pose: np.ndarray | None = None
    ref: np.ndarray | None = None
    true_pose: np.ndarray | None = None
    path: str = field(default="")

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return float(self.t[1] - self.t[0])

    def columns(self) -> list[str]:
        """Return the CSV columns this record has, in file order."""
        cols = ["t", *VOLT_COLUMNS]
        for name in ("pose", "ref", "true_pose"):
            if getattr(self, name) is not None:
                cols += list(_GROUPS[name])
        return cols


def nominal_allocation(params: StageParams | None = None) -> np.ndarray:
    """Return the software allocation ``A_nom`` (3, 3) [V / effort unit].

    The allocation of the paper's stage (its ``Jinv``, ``G0`` and stroke), with the
    geometry and stroke of ``params`` if given (the parts a twin keeps at their nominal
    values). ``v = v_bias + A_nom u`` maps a controller's effort to the voltages sent to
    the amplifier.
    """
    nominal = StageParams()
    if params is not None:
        nominal = nominal.replace(jinv=params.jinv, stroke_per_volt=params.stroke_per_volt)
    return allocation_matrix(nominal)


def volts_to_effort(volts: np.ndarray, params: StageParams) -> np.ndarray:
    """Return the effort ``u`` (n, 3) whose nominal allocation gives ``volts`` (n, 3) [V]."""
    a = nominal_allocation(params)
    return np.linalg.solve(a, (np.asarray(volts, dtype=float) - params.v_bias).T).T


def effort_to_volts(effort: np.ndarray, params: StageParams) -> np.ndarray:
    """Return the amplifier inputs ``v_bias + A_nom u`` (n, 3) [V] of an effort (n, 3)."""
    return params.v_bias + np.asarray(effort, dtype=float) @ nominal_allocation(params).T


def write_record(path: str | Path, rec: Record) -> Path:
    """Write a record as CSV (a header line, then one row per sample); atomic.

    Times with 7 decimals, voltages with 6 [V], poses with 6 [µm, µrad] (1 pm and 1 prad:
    far below the ADC's step).
    """
    cols = [rec.t, *rec.volts.T]
    for name in ("pose", "ref", "true_pose"):
        arr = getattr(rec, name)
        if arr is not None:
            cols += list(arr.T * DISPLAY_SCALE)
    row = ",".join(["%.7f"] + ["%.6f"] * (len(cols) - 1))
    body = "\n".join(row % r for r in zip(*(c.tolist() for c in cols), strict=True))
    return write_text_atomic(path, ",".join(rec.columns()) + "\n" + body + "\n")


def _bad_cell(path: Path, lines: list[str], header: list[str]) -> str:
    """Find the first malformed row of a CSV that numpy could not read; return the message."""
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != len(header):
            return (f"{path}, row {i}: {len(cells)} cells; expected {len(header)} "
                    f"({', '.join(header)})")
        for col, c in zip(header, cells, strict=True):
            try:
                v = float(c)
            except ValueError:
                return f"{path}, row {i}, column {col}: {c!r} is not a number"
            if not math.isfinite(v):
                return f"{path}, row {i}, column {col}: {c!r} is not finite"
    return f"{path}: not a CSV of numbers"


def _check_header(path: Path, header: list[str], need: tuple[str, ...],
                  allow: tuple[str, ...]) -> None:
    """Refuse, in one line naming the column, a header of other columns than allowed."""
    known = {"t"} | {c for g in allow for c in _GROUPS[g]}
    unknown = [c for c in header if c not in known]
    if unknown:
        raise ValueError(f"{path}, header: unknown column {unknown[0]!r}; allowed: "
                         f"{', '.join(['t', *(c for g in allow for c in _GROUPS[g])])}")
    if len(set(header)) != len(header):
        dup = next(c for c in header if header.count(c) > 1)
        raise ValueError(f"{path}, header: column {dup!r} appears twice")
    for g in ("t", *need):
        for c in (("t",) if g == "t" else _GROUPS[g]):
            if c not in header:
                raise ValueError(f"{path}, header: missing column {c!r}; this file needs "
                                 f"{', '.join(['t', *(x for n in need for x in _GROUPS[n])])}")
    for g in allow:
        have = [c for c in _GROUPS[g] if c in header]
        if have and len(have) != 3:
            miss = next(c for c in _GROUPS[g] if c not in header)
            raise ValueError(f"{path}, header: missing column {miss!r} (the {g} columns "
                             f"come in threes: {', '.join(_GROUPS[g])})")


def read_record(path: str | Path, *, need: tuple[str, ...] = ("volts",),
                allow: tuple[str, ...] = ("volts", "pose", "ref", "true_pose"),
                params: StageParams | None = None) -> Record:
    """Read and check a design or run CSV.

    Parameters
    ----------
    path : str or pathlib.Path
        The file: a header line naming the columns, then numbers.
    need : tuple of str, optional
        Column groups that must be there: ``volts`` (``v1..v3``), ``pose`` (``Z_um``,
        ...), ``ref``, ``true_pose``. ``t`` always must.
    allow : tuple of str, optional
        Column groups that may be there; any other column is refused.
    params : StageParams, optional
        The stage whose sample period, amplifier range and probe range the record is
        checked against; default the paper's.

    Returns
    -------
    Record

    Raises
    ------
    ValueError
        One line naming the file and the row or column: a missing or unknown column, a
        non-numeric or non-finite cell, a ``t`` that is not uniform or not at the stage's
        sample rate (refused, not resampled: a fit needs the samples the stage took), a
        record shorter than :data:`MIN_SAMPLES`, a voltage outside the amplifier range, a
        pose outside the probes' range.
    FileNotFoundError
        If the file does not exist.
    """
    p = StageParams() if params is None else params
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.splitlines()
    if not lines:
        raise ValueError(f"{path}: empty file; expected a header line and rows")
    header = [c.strip() for c in lines[0].split(",")]
    _check_header(path, header, need, allow)
    while len(lines) > 1 and not lines[-1].strip():
        lines.pop()
    for i, line in enumerate(lines[1:], start=2):  # numpy would skip them, shifting rows
        if not line.strip() or line.lstrip().startswith("#"):
            raise ValueError(f"{path}, row {i}: an empty or comment line; a record has one "
                             "row of numbers per sample after its header")
    try:
        with np.errstate(all="ignore"):
            data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    except ValueError:
        raise ValueError(_bad_cell(path, lines, header)) from None
    if data.shape[1] != len(header) or data.shape[0] == 0:
        raise ValueError(_bad_cell(path, lines, header) if data.size else
                         f"{path}: no data rows; needs at least {MIN_SAMPLES}")
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = (int(x) for x in np.argwhere(bad)[0])
        cell = lines[r + 1].split(",")[c].strip()
        raise ValueError(f"{path}, row {r + 2}, column {header[c]}: {cell!r} is not finite")
    n = data.shape[0]
    if n < MIN_SAMPLES:
        raise ValueError(f"{path}: {n} rows; needs at least {MIN_SAMPLES}")
    col = {c: data[:, i] for i, c in enumerate(header)}
    t = col["t"]
    steps = np.diff(t)
    tol = 1e-6 * p.dt + 2e-7  # the file's 7 decimals
    off = np.flatnonzero(np.abs(steps - p.dt) > tol)
    if off.size:
        r = int(off[0])
        raise ValueError(f"{path}, row {r + 3}, column t: step {steps[r]:.7g} s from the row "
                         f"before; allowed: a uniform step of {p.dt:g} s (the stage's "
                         f"{1.0 / p.dt:g} Hz; ztt does not resample a record)")
    volts = np.column_stack([col[c] for c in VOLT_COLUMNS])
    out = np.argwhere((volts < p.v_min) | (volts > p.v_max))
    if out.size:
        r, c = (int(x) for x in out[0])
        raise ValueError(f"{path}, row {r + 2}, column {VOLT_COLUMNS[c]}: {volts[r, c]:g} V "
                         f"is outside the amplifier range; allowed: {p.v_min:g} to "
                         f"{p.v_max:g} V")
    rec = Record(t=t, volts=volts, path=str(path))
    for g in ("pose", "ref", "true_pose"):
        if _GROUPS[g][0] in header:
            setattr(rec, g, np.column_stack([col[c] for c in _GROUPS[g]]) / DISPLAY_SCALE)
    if rec.pose is not None:
        gaps = rec.pose @ p.probe_geometry.T + p.gap0
        eps = 0.5 * p.adc_lsb
        out = np.argwhere((gaps < -eps) | (gaps > p.probe_range + eps))
        if out.size:
            r, j = (int(x) for x in out[0])
            raise ValueError(f"{path}, row {r + 2}: the pose puts probe {j + 1} at "
                             f"{gaps[r, j] * 1e6:.3f} um, outside its range; allowed: 0 to "
                             f"{p.probe_range * 1e6:g} um (a record with a probe out of "
                             "range cannot be fitted: lower the amplitude)")
    return rec
