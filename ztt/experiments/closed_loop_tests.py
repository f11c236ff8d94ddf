"""The paper's closed-loop experiments: tracking (Table 3), resolution and hysteresis.

Each function runs the baselines on the simulated stage and returns plain
results in SI plus the decimated traces the figures need; nothing here
prints or writes files (see :mod:`ztt.experiments.bench`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from baselines import (
    BatchResult,
    ClosedLoopResult,
    Controller,
    NoController,
    simulate,
    simulate_batch,
)
from ztt.experiments.calibrate import HYSTERESIS_CYCLES
from ztt_env import StageParams
from ztt_env.metrics import TrackingMetrics, hysteresis_pct, staircase_resolution_axes
from ztt_env.params import DEFAULT_DT
from ztt_env.plant import allocation_matrix
from ztt_env.references import Reference, make_reference
from ztt_env.traces import decimate

__all__ = [
    "TrackingRun", "run_tracking", "ResolutionRun", "run_resolution", "HysteresisRun",
    "run_hysteresis", "OpenLoopHysteresis", "open_loop_hysteresis",
    "staircase_reference", "sine_reference", "run_efforts", "run_tracking_seeds",
]


def run_efforts(efforts: np.ndarray, params: StageParams, seed: int) -> ClosedLoopResult:
    """Apply an open-loop effort sequence through the closed-loop kernel (no controller).

    The benchmark's open-loop experiments use the same compiled loop as its
    closed-loop ones (``baselines`` with the ``"none"`` controller and the
    efforts as the residual), so one kernel is compiled for the whole bench.

    Parameters
    ----------
    efforts : numpy.ndarray, shape (n_steps, 3)
        Effort per sample [effort units].
    params : StageParams
    seed : int
        Sensor-noise seed.

    Returns
    -------
    ClosedLoopResult
        Its ``q_true``, ``q_meas``, ``volts`` and ``flags`` are the open-loop
        response (the reference is zero; the divergence guard is off).
    """
    e = np.ascontiguousarray(efforts, dtype=float)
    zero = np.zeros(e.shape)  # C order, so the kernel sees the same array types as always
    ref = Reference(name="open_loop", dt=params.dt, pos=zero, vel=zero, acc=zero,
                    metric_start=0)
    return simulate(ref, NoController(None, params.dt), params, seed=seed, residual=e,
                    guard=1.0)


@dataclass
class TrackingRun:
    """One (reference, controller) tracking run.

    Attributes
    ----------
    metrics : TrackingMetrics
        docs/model.md §5 metrics over the reference proper (SI).
    diverged : bool
        The run left the divergence guard.
    t, ref, q_meas, err_meas : numpy.ndarray
        Decimated time [s] (n,), reference and measured pose (n, 3) and
        measured error (n, 3) [m, rad] for the figures.
    t_scored : float
        Start of the scored window, the reference proper [s] (the lead-in before
        it is not in the metrics).
    """

    metrics: TrackingMetrics
    diverged: bool
    t: np.ndarray
    ref: np.ndarray
    q_meas: np.ndarray
    err_meas: np.ndarray
    t_scored: float = 0.0


def run_tracking(reference: Reference, controller: Controller, params: StageParams,
                 seed: int) -> TrackingRun:
    """Track ``reference`` with ``controller`` and keep metrics and decimated traces.

    Parameters
    ----------
    reference : Reference
    controller : Controller
    params : StageParams
    seed : int
        Sensor-noise seed.

    Returns
    -------
    TrackingRun
    """
    r = simulate(reference, controller, params, seed=seed)
    sl = decimate(reference.n_steps)
    return TrackingRun(metrics=r.metrics, diverged=bool(r.diverged), t=r.t[sl].copy(),
                       ref=reference.pos[sl].copy(), q_meas=r.q_meas[sl].copy(),
                       err_meas=r.error_measured[sl].copy(),
                       t_scored=float(r.t[reference.metric_start]))


def run_tracking_seeds(reference: Reference, controller: Controller, params: StageParams,
                       seeds: list[int]) -> BatchResult:
    """Track ``reference`` once per noise seed in one compiled batch (metrics only, no traces).

    Parameters
    ----------
    reference : Reference
    controller : Controller
    params : StageParams
    seeds : list of int
        Sensor-noise seeds; run ``i`` equals ``simulate(..., seed=seeds[i])``.

    Returns
    -------
    BatchResult
        Per-seed metrics, arrays ``(len(seeds), 3)`` in SI.
    """
    return simulate_batch(reference, controller, params, seeds=list(seeds))


@dataclass
class ResolutionRun:
    """The staircase test under one controller.

    Attributes
    ----------
    resolution_measured, resolution_true : numpy.ndarray, shape (3,)
        ``2·3σ`` resolution from the measured and the true pose [m, rad, rad].
    distinguishable : list of bool
        Per axis: every staircase step exceeds the measured-pose resolution.
    t, ref, q_meas : numpy.ndarray
        Time [s] (n,), reference and measured pose (n, 3) [m, rad] (full
        rate: the figure needs the noise).
    """

    resolution_measured: np.ndarray
    resolution_true: np.ndarray
    distinguishable: list[bool]
    t: np.ndarray
    ref: np.ndarray
    q_meas: np.ndarray


def staircase_reference(quick: bool = False, dt: float = DEFAULT_DT) -> Reference:
    """Return the resolution-test staircase (20 nm / 900 nrad steps; shorter if ``quick``)."""
    if quick:
        return make_reference("staircase", dt=dt, n_steps=2, hold=0.2)
    return make_reference("staircase", dt=dt)


def run_resolution(reference: Reference, controller: Controller, params: StageParams,
                   seed: int) -> ResolutionRun:
    """Run the staircase and compute the per-axis resolution.

    Parameters
    ----------
    reference : Reference
        A ``staircase`` reference (its ``info["plateaus"]`` are used).
    controller : Controller
    params : StageParams
    seed : int

    Returns
    -------
    ResolutionRun

    Raises
    ------
    ValueError
        If ``reference`` has no plateaus (is not a staircase).
    """
    plateaus = reference.info.get("plateaus")
    if not plateaus:
        raise ValueError(f"reference {reference.name!r} has no info['plateaus']; the "
                         "resolution test needs a staircase")
    r = simulate(reference, controller, params, seed=seed)
    res_m = staircase_resolution_axes(r.q_meas, plateaus)
    res_t = staircase_resolution_axes(r.q_true, plateaus)
    step = np.abs(np.diff(np.asarray(reference.info["levels"]), axis=0)).min(axis=0)
    return ResolutionRun(resolution_measured=res_m, resolution_true=res_t,
                         distinguishable=[bool(step[i] > res_m[i]) for i in range(3)],
                         t=r.t.copy(), ref=reference.pos.copy(), q_meas=r.q_meas.copy())


@dataclass
class HysteresisRun:
    """The sine test under one controller.

    Attributes
    ----------
    pct_measured, pct_true : numpy.ndarray, shape (3,)
        Closed-loop hysteresis (maximum loop width over the output range) [%].
    ref, q_meas : numpy.ndarray, shape (n, 3)
        Decimated reference and measured pose over the metric window [m, rad].
    """

    pct_measured: np.ndarray
    pct_true: np.ndarray
    ref: np.ndarray
    q_meas: np.ndarray


def sine_reference(frequency: float, n_cycles: int = HYSTERESIS_CYCLES, quick: bool = False,
                   dt: float = DEFAULT_DT) -> Reference:
    """Return the hysteresis-test sine (in phase on the three axes, 0.8 × the default amplitude).

    Parameters
    ----------
    frequency : float
        Sine frequency [Hz], > 0 (the calibrated one, docs/model.md §4).
    n_cycles : int
        Whole cycles, >= 1.
    quick : bool
        A 0.5 Hz single cycle instead (a smoke run; not comparable).
    dt : float
        Sample period [s].
    """
    if quick:
        return make_reference("sine", dt=dt, frequency=0.5, n_cycles=1)
    return make_reference("sine", dt=dt, frequency=frequency, n_cycles=n_cycles)


def run_hysteresis(reference: Reference, controller: Controller, params: StageParams,
                   seed: int) -> HysteresisRun:
    """Run the sine test and measure the closed-loop hysteresis per axis.

    Parameters
    ----------
    reference : Reference
        A sine (any reference sweeping each axis up and down works).
    controller : Controller
    params : StageParams
    seed : int

    Returns
    -------
    HysteresisRun
    """
    r = simulate(reference, controller, params, seed=seed)
    s = reference.metric_start
    pm = np.array([hysteresis_pct(reference.pos[s:, j], r.q_meas[s:, j]) for j in range(3)])
    pt = np.array([hysteresis_pct(reference.pos[s:, j], r.q_true[s:, j]) for j in range(3)])
    sl = decimate(reference.n_steps - s)
    return HysteresisRun(pct_measured=pm, pct_true=pt, ref=reference.pos[s:][sl].copy(),
                         q_meas=r.q_meas[s:][sl].copy())


@dataclass
class OpenLoopHysteresis:
    """Open-loop Bouc–Wen loop of actuator 1 (quasi-static voltage cycles).

    Attributes
    ----------
    width_pct : dict
        Loop width [% of stroke] per cycle amplitude label (``"0-100 V"``,
        ``"50±5 V"``).
    curves : dict
        Per label ``(volts (n,), stroke (n,) [m])`` of the last cycle.
    """

    width_pct: dict[str, float]
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = field(repr=False)


def open_loop_hysteresis(params: StageParams, quick: bool = False) -> OpenLoopHysteresis:
    """Measure the open-loop piezo loop width at full and at small stroke.

    All three actuators get the same slow voltage cycle (noise and
    quantisation off, so the loop is the Bouc–Wen element's own); the stroke of
    actuator 1 is read back through the inverse kinematics from the true pose.
    The probes are not used (a full-stroke cycle moves the platform far
    beyond their range).

    Parameters
    ----------
    params : StageParams
    quick : bool
        Fewer samples per sweep.

    Returns
    -------
    OpenLoopHysteresis
    """
    p = params.replace(sensor_noise=False, quantization=False, cross_coupling=False,
                       probe_clip=False)
    n = 4000 if quick else 40000
    a = allocation_matrix(p)
    cycles: dict[str, np.ndarray] = {
        "0-100 V": np.concatenate([np.linspace(p.v_bias, p.v_max, n // 2),
                                   np.linspace(p.v_max, p.v_min, n),
                                   np.linspace(p.v_min, p.v_max, n),
                                   np.linspace(p.v_max, p.v_min, n)]),
        "50±5 V": p.v_bias + 5.0 * np.sin(2 * np.pi * np.arange(3 * n) / n),
    }
    widths, curves = {}, {}
    for label, v in cycles.items():
        dv = np.column_stack([v - p.v_bias] * 3)
        res = run_efforts(np.linalg.solve(a, dv.T).T, p, seed=0)
        delta = (np.asarray(p.jinv) @ res.q_true.T).T[:, 0]
        last = slice(v.size - 2 * n, v.size) if label == "0-100 V" else slice(n, v.size)
        widths[label] = hysteresis_pct(res.volts[last, 0], delta[last])
        sl = decimate(v[last].size)
        curves[label] = (res.volts[last, 0][sl].copy(), delta[last][sl].copy())
    return OpenLoopHysteresis(width_pct=widths, curves=curves)
