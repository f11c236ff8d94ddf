"""Tracking, hysteresis and resolution metrics for the ZΘxΘy stage.

Every function takes SI inputs (m for Z, rad for θx and θy, effort in the
input unit of the identified transfer functions) and returns SI outputs,
except the ``to_display`` / ``to_dict`` helpers, which convert to the
paper's display units (µm, µrad; or nm, nrad with ``scale=NANO_SCALE``).

Shape convention (``docs/model.md`` §1): a series is ``(n_steps, 3)`` with the
axes in the order :data:`ztt_env.paper.AXES` = ``("Z", "theta_x",
"theta_y")``; a batch is ``(n_envs, n_steps, 3)``. Statistics are taken over
the time axis (``axis=-2``) from sample ``start`` on, so that the lead-in and
dwell of a reference are left out.

The definitions follow ``docs/model.md`` §5:

- RMSE and max |error| per axis (:func:`rmse`, :func:`max_abs`);
- improvement % ``100 (1 - RMSE_new / RMSE_baseline)`` (:func:`improvement_pct`);
- closed-loop hysteresis %: maximum width of the output-vs-reference loop over
  the output range, × 100 (:func:`hysteresis_pct`);
- resolution: full width ``2 k σ`` of the ``± k σ`` noise band on settled
  staircase plateaus (:func:`staircase_resolution`);
- effort and saturation / probe-out counts (:func:`effort_stats`,
  :func:`count_flags`, :class:`TrackingMetrics`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ztt_env.flags import FLAG_PROBE, FLAG_SAT
from ztt_env.paper import AXES
from ztt_env.validation import (
    check_finite,
    check_index,
    check_int,
    check_number,
    check_same_shape,
)

__all__ = [
    "DISPLAY_SCALE",
    "ZERO_GUARD",
    "DISPLAY_UNITS",
    "NANO_SCALE",
    "NANO_UNITS",
    "TrackingMetrics",
    "count_flags",
    "effort_stats",
    "hysteresis_pct",
    "hysteresis_pct_axes",
    "improvement_pct",
    "max_abs",
    "rmse",
    "staircase_resolution",
    "staircase_resolution_axes",
    "to_display",
    "tracking_metrics",
]

#: Factor from SI (m, rad) to the display units µm and µrad.
DISPLAY_SCALE: float = 1e6
#: Display unit of each axis after multiplying by :data:`DISPLAY_SCALE`.
DISPLAY_UNITS: dict[str, str] = {"Z": "um", "theta_x": "urad", "theta_y": "urad"}
#: Factor from SI (m, rad) to nm and nrad.
NANO_SCALE: float = 1e9
#: Display unit of each axis after multiplying by :data:`NANO_SCALE`.
NANO_UNITS: dict[str, str] = {"Z": "nm", "theta_x": "nrad", "theta_y": "nrad"}


#: Floor of a denominator that may be 0 (a power, a mean square, a base's RMSE): far below
#: any such quantity of the stage, and its inverse is finite.
ZERO_GUARD = 1e-300

#: Fraction of the reference range cut at each end by :func:`hysteresis_pct`.
_HYST_EDGE = 0.02


# --------------------------------------------------------------------------- validation


def _as_series(x: Any, name: str, *, batched: bool = True) -> np.ndarray:
    """Return ``x`` as a float array of shape ``(n, 3)`` or ``(n_envs, n, 3)``."""
    a = np.asarray(x, dtype=float)
    allowed = "(n_steps, 3) or (n_envs, n_steps, 3)" if batched else "(n_steps, 3)"
    ndims = (2, 3) if batched else (2,)
    if a.ndim not in ndims or a.shape[-1] != 3:
        raise ValueError(f"{name} has shape {a.shape}; expected {allowed}")
    if a.shape[-2] == 0:
        raise ValueError(f"{name} has shape {a.shape}; it needs at least one sample")
    check_finite(name, a)
    return a


def _as_1d(x: Any, name: str) -> np.ndarray:
    """Return ``x`` as a finite, non-empty float array of shape ``(n,)``."""
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name} has shape {a.shape}; expected (n_steps,)")
    if a.size == 0:
        raise ValueError(f"{name} has shape {a.shape}; it needs at least one sample")
    check_finite(name, a)
    return a


# --------------------------------------------------------------------------- error stats


def rmse(err: Any, start: int = 0) -> np.ndarray:
    """Root-mean-square of an error series per axis.

    Parameters
    ----------
    err : array_like, shape (n_steps, 3) or (n_envs, n_steps, 3)
        Error series in SI (m for Z, rad for θx, θy), e.g. ``q - q_ref``.
    start : int, optional
        First sample included (``0 <= start < n_steps``); earlier samples
        (lead-in, dwell) are ignored. Default 0.

    Returns
    -------
    numpy.ndarray, shape (3,) or (n_envs, 3)
        ``sqrt(mean(err[start:]**2))`` per axis, in the unit of ``err``.

    Raises
    ------
    ValueError
        If ``err`` has the wrong shape, contains NaN/inf, or ``start`` is out
        of range.
    """
    e = _as_series(err, "err")
    s = check_index("start", start, e.shape[-2])
    return np.sqrt(np.mean(e[..., s:, :] ** 2, axis=-2))


def max_abs(err: Any, start: int = 0) -> np.ndarray:
    """Maximum absolute value of an error series per axis.

    Parameters
    ----------
    err : array_like, shape (n_steps, 3) or (n_envs, n_steps, 3)
        Error series in SI (m for Z, rad for θx, θy).
    start : int, optional
        First sample included (``0 <= start < n_steps``). Default 0.

    Returns
    -------
    numpy.ndarray, shape (3,) or (n_envs, 3)
        ``max(|err[start:]|)`` per axis, in the unit of ``err``.

    Raises
    ------
    ValueError
        If ``err`` has the wrong shape, contains NaN/inf, or ``start`` is out
        of range.
    """
    e = _as_series(err, "err")
    s = check_index("start", start, e.shape[-2])
    return np.max(np.abs(e[..., s:, :]), axis=-2)


def improvement_pct(rmse_baseline: Any, rmse_new: Any) -> np.ndarray | float:
    """Relative improvement of an RMSE over a baseline, in percent.

    ``100 * (1 - rmse_new / rmse_baseline)``, elementwise with broadcasting;
    as in the paper's Table 3 with the PID as the baseline and SMC-NDO as the
    new controller. Positive means the new controller is better.

    Parameters
    ----------
    rmse_baseline : float or array_like
        Baseline RMSE(s), strictly positive, any unit.
    rmse_new : float or array_like
        New RMSE(s), non-negative, same unit as ``rmse_baseline``.

    Returns
    -------
    float or numpy.ndarray
        Improvement in % (a float if both inputs are scalars).

    Raises
    ------
    ValueError
        If a baseline is not strictly positive, a new value is negative, an
        input is not finite, or the shapes do not broadcast.
    """
    b = np.asarray(rmse_baseline, dtype=float)
    n = np.asarray(rmse_new, dtype=float)
    check_finite("rmse_baseline", b)
    check_finite("rmse_new", n)
    if np.any(b <= 0.0):
        raise ValueError(f"rmse_baseline={rmse_baseline!r} must be > 0 (an RMSE of a "
                         "baseline that tracks imperfectly)")
    if np.any(n < 0.0):
        raise ValueError(f"rmse_new={rmse_new!r} must be >= 0")
    try:
        out = 100.0 * (1.0 - n / b)
    except ValueError as exc:
        raise ValueError(f"rmse_baseline shape {b.shape} and rmse_new shape {n.shape} "
                         "do not broadcast") from exc
    if out.ndim == 0:
        return float(out)
    return out


def to_display(values_si: Any, scale: float = DISPLAY_SCALE) -> dict[str, float]:
    """Convert a per-axis SI vector to a dict in display units.

    Parameters
    ----------
    values_si : array_like, shape (3,)
        Values in m (Z) and rad (θx, θy).
    scale : float, optional
        Multiplier applied to all three axes: :data:`DISPLAY_SCALE` (1e6,
        giving µm / µrad, units :data:`DISPLAY_UNITS`, the default) or
        :data:`NANO_SCALE` (1e9, giving nm / nrad, units :data:`NANO_UNITS`).

    Returns
    -------
    dict of str to float
        ``{"Z": ..., "theta_x": ..., "theta_y": ...}`` as plain floats.

    Raises
    ------
    ValueError
        If ``values_si`` is not of shape (3,) or is not finite.
    """
    v = np.asarray(values_si, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"values_si has shape {v.shape}; expected (3,) in the axis order "
                         f"{AXES}")
    check_finite("values_si", v)
    return {ax: float(x * scale) for ax, x in zip(AXES, v, strict=True)}


def _raw_dict(values: np.ndarray) -> dict[str, float]:
    return {ax: float(x) for ax, x in zip(AXES, values, strict=True)}


# --------------------------------------------------------------------------- effort, flags


def effort_stats(effort: Any, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """RMS and maximum absolute control effort per axis.

    Parameters
    ----------
    effort : array_like, shape (n_steps, 3) or (n_envs, n_steps, 3)
        Cartesian control effort ``u``, in effort units (the input unit of the
        identified transfer functions, ``docs/model.md`` §2).
    start : int, optional
        First sample included (``0 <= start < n_steps``). Default 0.

    Returns
    -------
    rms : numpy.ndarray, shape (3,) or (n_envs, 3)
        ``sqrt(mean(u[start:]**2))`` per axis [effort units].
    max_abs : numpy.ndarray, shape (3,) or (n_envs, 3)
        ``max(|u[start:]|)`` per axis [effort units].

    Raises
    ------
    ValueError
        If ``effort`` has the wrong shape, contains NaN/inf, or ``start`` is
        out of range.
    """
    u = _as_series(effort, "effort")
    s = check_index("start", start, u.shape[-2])
    tail = u[..., s:, :]
    return np.sqrt(np.mean(tail**2, axis=-2)), np.max(np.abs(tail), axis=-2)


def count_flags(flags: Any, bit: int, start: int = 0) -> int | np.ndarray:
    """Count the samples whose flags have a given bit set.

    Parameters
    ----------
    flags : array_like of int, shape (n_steps,) or (n_envs, n_steps)
        Per-step flag words from the plant (``ztt_env.plant.FLAG_SAT`` = 1:
        an amplifier clipped; ``FLAG_PROBE`` = 2: a probe out of range).
    bit : int
        Bit mask to test (e.g. 1 or 2), a positive integer.
    start : int, optional
        First sample included (``0 <= start < n_steps``). Default 0.

    Returns
    -------
    int or numpy.ndarray of int, shape (n_envs,)
        Number of samples in ``flags[..., start:]`` with ``flags & bit != 0``.

    Raises
    ------
    ValueError
        If ``flags`` is not 1-D or 2-D integer data, ``bit`` is not a positive
        integer, or ``start`` is out of range.
    """
    f = np.asarray(flags)
    if f.ndim not in (1, 2) or f.shape[-1] == 0:
        raise ValueError(f"flags has shape {f.shape}; expected (n_steps,) or (n_envs, n_steps)")
    if not (np.issubdtype(f.dtype, np.integer) or np.issubdtype(f.dtype, np.bool_)):
        raise ValueError(f"flags has dtype {f.dtype}; expected an integer dtype")
    bit = check_int("bit", bit, 1)
    s = check_index("start", start, f.shape[-1])
    hits = (f[..., s:].astype(np.int64) & int(bit)) != 0
    counts = np.count_nonzero(hits, axis=-1)
    if f.ndim == 1:
        return int(counts)
    return counts.astype(np.int64)


# --------------------------------------------------------------------------- tracking


@dataclass(frozen=True)
class TrackingMetrics:
    """Tracking statistics of one closed-loop run.

    All error statistics are per axis in SI (m for Z, rad for θx, θy), in the
    axis order :data:`ztt_env.paper.AXES`, taken over the samples
    ``[start:]`` given to :func:`tracking_metrics`.

    Attributes
    ----------
    rmse_measured : numpy.ndarray, shape (3,)
        RMSE of the measured-pose error ``q_meas - ref`` [m, rad, rad].
    rmse_true : numpy.ndarray, shape (3,)
        RMSE of the true-pose error ``q_true - ref`` [m, rad, rad].
    max_error_measured : numpy.ndarray, shape (3,)
        Maximum |measured-pose error| [m, rad, rad].
    max_error_true : numpy.ndarray, shape (3,)
        Maximum |true-pose error| [m, rad, rad].
    effort_rms : numpy.ndarray, shape (3,)
        RMS of the control effort [effort units].
    effort_max : numpy.ndarray, shape (3,)
        Maximum |control effort| [effort units].
    saturation_count : int
        Number of samples in which an amplifier clipped.
    probe_out_count : int
        Number of samples in which a probe was out of its range.
    n_samples : int
        Number of samples the statistics cover.
    """

    rmse_measured: np.ndarray
    rmse_true: np.ndarray
    max_error_measured: np.ndarray
    max_error_true: np.ndarray
    effort_rms: np.ndarray
    effort_max: np.ndarray
    saturation_count: int
    probe_out_count: int
    n_samples: int

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-serialisable dict in display units.

        Returns
        -------
        dict
            ``rmse_measured``, ``rmse_true``, ``max_error_measured`` and
            ``max_error_true`` as ``{"Z": µm, "theta_x": µrad, "theta_y":
            µrad}``; ``effort_rms`` and ``effort_max`` as ``{"Z": ..., ...}``
            in effort units (not scaled); ``saturation_count``,
            ``probe_out_count`` and ``n_samples`` as ints; ``units`` =
            ``{"Z": "um", "theta_x": "urad", "theta_y": "urad", "effort":
            "effort units"}``.
        """
        return {
            "rmse_measured": to_display(self.rmse_measured),
            "rmse_true": to_display(self.rmse_true),
            "max_error_measured": to_display(self.max_error_measured),
            "max_error_true": to_display(self.max_error_true),
            "effort_rms": _raw_dict(self.effort_rms),
            "effort_max": _raw_dict(self.effort_max),
            "saturation_count": int(self.saturation_count),
            "probe_out_count": int(self.probe_out_count),
            "n_samples": int(self.n_samples),
            "units": {**DISPLAY_UNITS, "effort": "effort units"},
        }


def tracking_metrics(
    ref_pos: Any,
    q_meas: Any,
    q_true: Any,
    effort: Any,
    flags: Any,
    start: int,
    sat_bit: int = FLAG_SAT,
    probe_bit: int = FLAG_PROBE,
) -> TrackingMetrics:
    """Compute the tracking statistics of one run.

    Parameters
    ----------
    ref_pos : array_like, shape (n_steps, 3)
        Reference pose [m, rad, rad].
    q_meas : array_like, shape (n_steps, 3)
        Measured pose (what the controller saw) [m, rad, rad].
    q_true : array_like, shape (n_steps, 3)
        True pose of the platform [m, rad, rad].
    effort : array_like, shape (n_steps, 3)
        Cartesian control effort [effort units].
    flags : array_like of int, shape (n_steps,)
        Per-step plant flags.
    start : int
        First sample of the reference proper (``0 <= start < n_steps``);
        lead-in and dwell before it are excluded from every statistic.
    sat_bit : int, optional
        Flag mask of an amplifier clip; default 1 (``ztt_env.plant.FLAG_SAT``).
    probe_bit : int, optional
        Flag mask of a probe out of range; default 2
        (``ztt_env.plant.FLAG_PROBE``).

    Returns
    -------
    TrackingMetrics
        Errors are ``q_meas - ref_pos`` and ``q_true - ref_pos``.

    Raises
    ------
    ValueError
        If a shape is wrong, the lengths differ, an input is not finite, or
        ``start`` is out of range.
    """
    arrays = {
        "ref_pos": _as_series(ref_pos, "ref_pos", batched=False),
        "q_meas": _as_series(q_meas, "q_meas", batched=False),
        "q_true": _as_series(q_true, "q_true", batched=False),
        "effort": _as_series(effort, "effort", batched=False),
    }
    check_same_shape(arrays)
    n = arrays["ref_pos"].shape[0]
    f = np.asarray(flags)
    if f.shape != (n,):
        raise ValueError(f"flags has shape {f.shape}; expected ({n},) to match ref_pos")
    s = check_index("start", start, n)
    e_meas = arrays["q_meas"] - arrays["ref_pos"]
    e_true = arrays["q_true"] - arrays["ref_pos"]
    u_rms, u_max = effort_stats(arrays["effort"], s)
    return TrackingMetrics(
        rmse_measured=rmse(e_meas, s),
        rmse_true=rmse(e_true, s),
        max_error_measured=max_abs(e_meas, s),
        max_error_true=max_abs(e_true, s),
        effort_rms=u_rms,
        effort_max=u_max,
        saturation_count=int(count_flags(f, sat_bit, s)),
        probe_out_count=int(count_flags(f, probe_bit, s)),
        n_samples=n - s,
    )


# --------------------------------------------------------------------------- hysteresis


def _branch_curve(r: np.ndarray, y: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, ...]:
    """Bin-average one branch; return the per-bin mean reference and output."""
    nb = edges.size - 1
    idx = np.searchsorted(edges, r, side="right") - 1
    keep = (idx >= 0) & (idx < nb)
    idx = idx[keep]
    cnt = np.bincount(idx, minlength=nb)
    sum_r = np.bincount(idx, weights=r[keep], minlength=nb)
    sum_y = np.bincount(idx, weights=y[keep], minlength=nb)
    ok = cnt > 0
    return sum_r[ok] / cnt[ok], sum_y[ok] / cnt[ok]


def hysteresis_pct(reference: Any, output: Any, start: int = 0, n_bins: int = 200) -> float:
    """Closed-loop hysteresis: maximum loop width over the output range, in %.

    The output-vs-reference loop (``docs/model.md`` §5) is split into its rising
    branch (samples where the reference increases) and its falling branch
    (reference decreases; samples with a flat reference are dropped). The
    reference range, less 2% at each end where the branches meet and the
    width is ill-defined, is cut into ``n_bins`` equal bins. In each bin,
    each branch's samples are averaged (reference and output both), so that
    white noise on the output averages out; each branch's bin means are then
    linearly interpolated onto the bin centres inside the overlap of both
    branches, so that a branch sampled unevenly within a bin is not biased.
    The width is ``w(r) = |y_up(r) - y_down(r)|`` and the result is
    ``100 * max(w) / (max(output) - min(output))``.

    For ``r = sin(ωt)`` and ``y = sin(ωt - φ)`` the width is
    ``2 sin(φ) sqrt(1 - r²)``, maximal at ``r = 0``, and the result is
    ``100 sin(φ)``.

    Parameters
    ----------
    reference : array_like, shape (n_steps,)
        Reference (commanded) series, e.g. a sine over whole cycles, in any
        unit (SI in this project). It should be noise-free: its sample-to-
        sample sign of change decides the branch.
    output : array_like, shape (n_steps,)
        Output series (measured or true pose on the same axis).
    start : int, optional
        First sample used (``0 <= start < n_steps``). Default 0.
    n_bins : int, optional
        Number of reference bins (>= 2). Default 200. More bins resolve the
        loop shape better; fewer average more noise per bin.

    Returns
    -------
    float
        Hysteresis in % of the output range (0 for a memoryless output).

    Raises
    ------
    ValueError
        If the shapes are wrong or differ, an input is not finite, ``start``
        or ``n_bins`` is out of range, the reference has no range, the output
        is constant, or the data lack a rising and a falling branch over a
        common part of the reference range.
    """
    r_all = _as_1d(reference, "reference")
    y_all = _as_1d(output, "output")
    if r_all.shape != y_all.shape:
        raise ValueError(f"reference has shape {r_all.shape} and output {y_all.shape}; "
                         "they must have the same length")
    n_bins = check_int("n_bins", n_bins, 2)
    s = check_index("start", start, r_all.size)
    r, y = r_all[s:], y_all[s:]
    if r.size < 3:
        raise ValueError(f"only {r.size} samples after start={s}; need at least 3")
    y_span = float(np.max(y) - np.min(y))
    if y_span <= 0.0:
        raise ValueError("output is constant over [start:]; the loop width is undefined")
    r_lo, r_hi = float(np.min(r)), float(np.max(r))
    if r_hi <= r_lo:
        raise ValueError("reference is constant over [start:]; it must sweep a range")

    dr = np.gradient(r)
    up, down = dr > 0.0, dr < 0.0
    margin = _HYST_EDGE * (r_hi - r_lo)
    edges = np.linspace(r_lo + margin, r_hi - margin, int(n_bins) + 1)
    ru, yu = _branch_curve(r[up], y[up], edges)
    rd, yd = _branch_curve(r[down], y[down], edges)
    if ru.size < 2 or rd.size < 2:
        raise ValueError("the reference needs both rising and falling segments across "
                         "its range (e.g. a sine over whole cycles)")
    centres = 0.5 * (edges[:-1] + edges[1:])
    lo, hi = max(ru[0], rd[0]), min(ru[-1], rd[-1])
    grid = centres[(centres >= lo) & (centres <= hi)]
    if grid.size == 0:
        raise ValueError("the rising and falling branches do not overlap in reference")
    width = np.abs(np.interp(grid, ru, yu) - np.interp(grid, rd, yd))
    return float(100.0 * np.max(width) / y_span)


def hysteresis_pct_axes(
    reference: Any, output: Any, start: int = 0, n_bins: int = 200
) -> np.ndarray:
    """Apply :func:`hysteresis_pct` to each axis of a 3-axis run.

    Parameters
    ----------
    reference : array_like, shape (n_steps, 3)
        Reference pose [m, rad, rad]; each axis must sweep up and down.
    output : array_like, shape (n_steps, 3)
        Output pose [m, rad, rad].
    start : int, optional
        First sample used (``0 <= start < n_steps``). Default 0.
    n_bins : int, optional
        Number of reference bins per axis. Default 200.

    Returns
    -------
    numpy.ndarray, shape (3,)
        Hysteresis % per axis, in the order :data:`ztt_env.paper.AXES`.

    Raises
    ------
    ValueError
        As :func:`hysteresis_pct`, or if the shapes are not (n_steps, 3).
    """
    r = _as_series(reference, "reference", batched=False)
    y = _as_series(output, "output", batched=False)
    check_same_shape({"reference": r, "output": y})
    return np.array([hysteresis_pct(r[:, i], y[:, i], start, n_bins) for i in range(3)])


# --------------------------------------------------------------------------- resolution


def _check_plateaus(plateaus: Any, n: int) -> list[tuple[int, int]]:
    try:
        pairs = [tuple(p) for p in plateaus]
    except TypeError as exc:
        raise ValueError(f"plateaus={plateaus!r} must be a sequence of (start, stop) "
                         "index pairs") from exc
    if len(pairs) == 0:
        raise ValueError("plateaus is empty; give at least one (start, stop) pair")
    out = []
    for p in pairs:
        if len(p) != 2 or not all(
            isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in p
        ):
            raise ValueError(f"plateau {p!r} must be a pair of integers (start, stop)")
        a, b = int(p[0]), int(p[1])
        if not 0 <= a < b <= n or b - a < 2:
            raise ValueError(f"plateau ({a}, {b}) is out of range; need 0 <= start, "
                             f"start + 2 <= stop <= {n} (stop exclusive)")
        out.append((a, b))
    return out


def staircase_resolution(
    output: Any, plateaus: Sequence[tuple[int, int]], k_sigma: float = 3.0
) -> dict[str, Any]:
    """Resolution of one axis from the settled plateaus of a staircase test.

    Definition (``docs/model.md`` §5: the smallest step that stays
    distinguishable, i.e. whose levels are separated by more than the ± noise
    band). On each plateau the output is averaged and its deviations about
    that mean are pooled into one noise standard deviation ``σ`` (pooled
    over plateaus with ``n_samples - n_plateaus`` degrees of freedom). The
    noise band around a level is ``± k σ``; two levels whose bands do not
    overlap are distinguishable, which needs a step larger than the band's
    full width, so the resolution is ``2 k σ``. This is how the paper's
    "±4 nm" noise band corresponds to an 8 nm minimum resolution: the band's
    half-width is quoted with ±, and the resolution is its full width.

    Parameters
    ----------
    output : array_like, shape (n_steps,)
        Output series on one axis in SI (m for Z, rad for θ).
    plateaus : sequence of (int, int)
        ``(start, stop)`` index ranges (``stop`` exclusive, at least two
        samples each) of settled plateaus, in time order.
    k_sigma : float, optional
        Half-width of the noise band in units of ``σ`` (> 0). Default 3.

    Returns
    -------
    dict
        ``resolution`` (float, ``2 k σ``, SI), ``sigma`` (float, pooled σ,
        SI), ``band`` (float, ``k σ``, the ± half-width, SI), ``steps`` (list
        of float, signed differences of consecutive plateau means, SI),
        ``distinguishable`` (list of bool, ``|step| > resolution``),
        ``k_sigma`` (float), ``means`` and ``stds`` (list of float, per
        plateau, SI; ``stds`` about each plateau's mean, ``ddof=1``).

    Raises
    ------
    ValueError
        If ``output`` is not a finite 1-D series, a plateau is malformed or
        out of range, or ``k_sigma`` is not positive.
    """
    y = _as_1d(output, "output")
    k = check_number("k_sigma", k_sigma, 0.0, lo_open=True)
    pairs = _check_plateaus(plateaus, y.size)
    means, stds, ss, dof = [], [], 0.0, 0
    for a, b in pairs:
        seg = y[a:b]
        m = float(np.mean(seg))
        dev2 = float(np.sum((seg - m) ** 2))
        means.append(m)
        stds.append(float(np.sqrt(dev2 / (seg.size - 1))))
        ss += dev2
        dof += seg.size - 1
    sigma = float(np.sqrt(ss / dof))
    resolution = 2.0 * k * sigma
    steps = [float(v) for v in np.diff(means)]
    return {
        "resolution": resolution,
        "sigma": sigma,
        "band": k * sigma,
        "steps": steps,
        "distinguishable": [bool(abs(st) > resolution) for st in steps],
        "k_sigma": k,
        "means": means,
        "stds": stds,
    }


def staircase_resolution_axes(
    output: Any,
    plateaus: Sequence[tuple[int, int]] | Mapping[str, Sequence[tuple[int, int]]],
    k_sigma: float = 3.0,
) -> np.ndarray:
    """Apply :func:`staircase_resolution` to each axis and return the resolutions.

    Parameters
    ----------
    output : array_like, shape (n_steps, 3)
        Output pose [m, rad, rad].
    plateaus : sequence of (int, int), or mapping of axis name to such
        Plateau index ranges shared by all axes, or one list per axis keyed
        by ``"Z"``, ``"theta_x"``, ``"theta_y"`` (for staircases that step
        the axes at different times).
    k_sigma : float, optional
        Half-width of the noise band in units of ``σ``. Default 3.

    Returns
    -------
    numpy.ndarray, shape (3,)
        Resolution ``2 k σ`` per axis [m, rad, rad].

    Raises
    ------
    ValueError
        As :func:`staircase_resolution`, or if ``output`` is not (n_steps, 3)
        or a mapping lacks an axis.
    """
    y = _as_series(output, "output", batched=False)
    if isinstance(plateaus, Mapping):
        missing = [ax for ax in AXES if ax not in plateaus]
        if missing:
            raise ValueError(f"plateaus lacks axes {missing}; keys must be {AXES}")
        per_axis = [plateaus[ax] for ax in AXES]
    else:
        per_axis = [plateaus] * 3
    return np.array([
        staircase_resolution(y[:, i], per_axis[i], k_sigma)["resolution"] for i in range(3)
    ])
