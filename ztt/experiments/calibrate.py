"""``ztt calibrate``: what the paper leaves free, fitted to its PID rows (docs/model.md §4, v2).

Only reference parameters move, never a plant or controller parameter, and
where the paper states a quantity the fit may not move it:

- **spiral**: the amplitudes are the paper's (its SMC-NDO maximum errors
  divided by the same errors as a percentage of the motion,
  :func:`spiral_amplitude`); the duration is the one free parameter for its
  three PID cells, which therefore test the model.
- **star, logo**: the duration and the three per-axis amplitudes are fitted,
  each amplitude at most the shape's default (which keeps every probe in
  range), and the in-plane ratio θx:θy within a factor
  :data:`PROPORTION_FACTOR` of the shape's own proportion
  (:func:`shape_proportion`: a regular star 1, the logo's letter height over
  the width of the row R M R L).
- **hysteresis**: one sine frequency for the three axes, fitted to the PID
  hysteresis row; SMC and SMC-NDO hysteresis are then predictions.

Every run uses the noise seeds
:data:`~ztt_env.calibration.CALIBRATION_NOISE_SEEDS`, which the benchmark
refuses. Every PID residual (sim / paper) is recorded.

Method. Under PID the tracking error is dominated by the integral loop's lag,
so the RMSE of axis ``j`` is close to ``k_j a_j / T`` (amplitude over
duration). From a run at ``(T, a)`` giving RMSE ``m_j``, ``k_j = m_j T / a_j``;
the log-speeds ``x_j = log(a_j / T)`` that minimise the squared log residuals
``sum_j (log(k_j) + x_j - log(r_j))²`` under the proportion bound are the
unconstrained ones with ``x_θx - x_θy`` clipped into the bound (the mean of
the two kept); the longest duration at which every amplitude stays within its
maximum is then ``T = min_j a_max_j / exp(x_j)``. For the spiral only ``T``
moves: ``log T`` is shifted by the mean log residual. The step is repeated
(it absorbs the noise floor and the cross-axis coupling) until it moves the
parameters by less than ``tol`` or ``max_iter`` runs are spent; the iterate
with the smallest squared log residual is kept. The hysteresis width under
PID grows in proportion to the frequency (the loop's phase lag), so its
frequency is fitted the same way.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from baselines import make_controller, simulate, simulate_batch
from ztt_env import StageParams, __version__
from ztt_env.calibration import (
    AMPLITUDE_KEYS,
    CALIBRATION_FORMAT_VERSION,
    CALIBRATION_NOISE_SEEDS,
    plant_sha256,
)
from ztt_env.files import write_json_atomic
from ztt_env.metrics import DISPLAY_SCALE, hysteresis_pct
from ztt_env.paper import AXES, paper_results
from ztt_env.references import (
    DEFAULT_AMPLITUDE,
    DEFAULT_DURATION,
    EVALUATION_NAMES,
    check_in_range,
    make_reference,
)
from ztt_env.references.shapes import logo_proportion

__all__ = ["check_calibration_references", "calibrate", "calibrate_reference",
           "calibrate_hysteresis", "write_calibration",
           "spiral_amplitude", "shape_proportion", "PROPORTION_FACTOR", "HYSTERESIS_CYCLES",
           "CALIBRATION_FILE", "TOL"]

#: Duration bounds of a calibrated reference [s] (keeps ``ztt bench`` fast).
DURATION_RANGE = (2.0, 400.0)
#: Frequency bounds of the hysteresis sine [Hz].
FREQUENCY_RANGE = (1e-3, 1.0)
#: Where the fit of the hysteresis sine's frequency starts [Hz].
FIRST_FREQUENCY = 0.01
#: The in-plane ratio θx:θy may differ from the shape's own by at most this factor.
PROPORTION_FACTOR = 3.0
#: A fit stops when a step moves every parameter by less than this (relative).
TOL = 1e-3
#: Cycles of the hysteresis sine.
HYSTERESIS_CYCLES = 2
#: File name ``ztt calibrate`` writes in its output directory.
CALIBRATION_FILE = "calibration.json"

Log = Callable[[str], None]
#: The free parameters of one fit: a :data:`Shape` or a frequency [Hz].
P = TypeVar("P")
#: A reference's free parameters: ``(duration [s], amplitude (3,) [m, rad, rad])``.
Shape = tuple[float, np.ndarray]


def spiral_amplitude() -> np.ndarray:
    """Return the spiral's per-axis amplitude the paper implies [m, rad, rad], shape (3,).

    The paper gives the SMC-NDO maximum errors on the spiral (nm, nrad) and
    the same errors as a percentage of "the output displacement and
    rotations"; their quotient is the range of the motion, and the amplitude
    is half of it (about 12.2 µm, 366 µrad, 220 µrad).
    """
    p = paper_results()["max_tracking_error_smcndo"]
    err = p["spiral"]
    pct = p["spiral_error_pct_of_motion"]
    max_err = np.array([err["Z_nm"], err["theta_x_nrad"], err["theta_y_nrad"]]) * 1e-9
    return 0.5 * max_err / (np.array([pct[ax] for ax in AXES]) / 100.0)


def shape_proportion(name: str) -> float | None:
    """Return a shape's own in-plane proportion θx:θy (half-range over half-range).

    Parameters
    ----------
    name : str
        ``"star"`` (1: a regular star, its two half-ranges equal), ``"logo"``
        (the letters' height over the width of the row, about 0.30, computed
        from the letter strokes) or ``"spiral"`` (None: its amplitudes are
        the paper's, not fitted).

    Raises
    ------
    ValueError
        On another name.
    """
    if name == "star":
        return 1.0
    if name == "logo":
        return logo_proportion()
    if name == "spiral":
        return None
    raise ValueError(f"unknown evaluation reference {name!r}; allowed: {list(EVALUATION_NAMES)}")


def _fixed_point(label: str, x: P, run: Callable[[P], np.ndarray], target: np.ndarray,
                 step: Callable[[P, np.ndarray], tuple[P, float]], tol: float, max_iter: int,
                 log: Log | None, describe: Callable[[P], str],
                 what: str) -> tuple[P, np.ndarray, int]:
    """Iterate the fixed-point step of the module docstring from ``x``.

    Parameters
    ----------
    label : str
        The fit's name in the log lines.
    x : tuple or float
        The first iterate (``(duration [s], amplitude (3,) [m, rad, rad])`` or
        a frequency [Hz]).
    run : callable
        ``run(x)``: the PID result the fit matches, shape (3,), in the units of
        ``target``.
    target : numpy.ndarray, shape (3,)
        The paper's values.
    step : callable
        ``step(x, m)``: the next iterate and how far it moved (relative).
    tol : float
        Stop when a step moves less than this.
    max_iter : int
        Runs at the most, >= 1.
    log : callable, optional
        Receives one line per run.
    describe : callable
        ``describe(x)``: the iterate in a log line.
    what : str
        What the ratios of a log line are.

    Returns
    -------
    x : tuple or float
        The iterate with the smallest ``sum(log(m / target)²)`` (the first of equals).
    m : numpy.ndarray, shape (3,)
        Its result.
    iterations : int
        The runs made.

    Raises
    ------
    ValueError
        If ``max_iter < 1``.
    """
    if int(max_iter) < 1:
        raise ValueError(f"max_iter={max_iter!r} must be >= 1")
    runs: list[tuple[float, P, np.ndarray]] = []
    it = 0
    for it in range(1, int(max_iter) + 1):
        m = run(x)
        runs.append((float(np.sum(np.log(m / target) ** 2)), x, m))
        if log is not None:
            log(f"  {label:7s} iter {it:2d}: {describe(x)}, {what} = "
                + " ".join(f"{r:5.3f}" for r in m / target))
        x, moved = step(x, m)
        if moved < tol:
            break
    _, best, m = min(runs, key=lambda r: r[0])
    return best, m, it


def _pid_rmse(name: str, duration: float, amp: np.ndarray, params: StageParams,
              seeds: Sequence[int]) -> np.ndarray:
    """Mean measured-pose PID RMSE over ``seeds`` [m, rad], shape (3,)."""
    ref = make_reference(name, dt=params.dt, duration=duration, amplitude=amp)
    out = simulate_batch(ref, make_controller("pid", dt=params.dt), params, seeds=list(seeds))
    if out.diverged.any() or out.probe_out_count.any() or out.saturation_count.any():
        raise ValueError(f"PID run of {name!r} at duration {duration:.3g} s, amplitude "
                         f"{amp.tolist()} diverged, saturated or left the probe range")
    return out.rmse_measured.mean(axis=0)


def _step(name: str, duration: float, amp: np.ndarray, m: np.ndarray, target: np.ndarray,
          a_max: np.ndarray, proportion: float | None) -> tuple[float, np.ndarray]:
    """One fixed-point step (module docstring): the next ``(duration, amplitude)``."""
    if proportion is None:  # spiral: amplitudes fixed, log T shifted by the mean residual
        t = duration * float(np.exp(np.mean(np.log(m / target))))
        return float(np.clip(t, *DURATION_RANGE)), amp
    k = m * duration / amp
    x = np.log(target / k)  # unconstrained log-speeds
    lo, hi = np.log(proportion / PROPORTION_FACTOR), np.log(proportion * PROPORTION_FACTOR)
    d = float(np.clip(x[1] - x[2], lo, hi))
    mid = 0.5 * (x[1] + x[2])
    x[1], x[2] = mid + 0.5 * d, mid - 0.5 * d
    speed = np.exp(x)
    t = float(np.clip(np.min(a_max / speed), *DURATION_RANGE))
    return t, np.minimum(speed * t, a_max)


def calibrate_reference(name: str, params: StageParams | None = None,
                        seeds: Sequence[int] = CALIBRATION_NOISE_SEEDS, tol: float = TOL,
                        max_iter: int = 15, log: Log | None = None) -> dict[str, Any]:
    """Fit one reference's free parameters to the paper's PID RMSEs.

    Parameters
    ----------
    name : str
        One of :data:`~ztt_env.references.EVALUATION_NAMES`.
    params : StageParams, optional
        Plant (default ``StageParams()``).
    seeds : sequence of int
        Sensor-noise seeds of the PID runs (the RMSE is their mean).
    tol : float
        Stop when a step changes the duration and every amplitude by less
        than this relative amount.
    max_iter : int
        Maximum number of PID runs, >= 1.
    log : callable, optional
        Receives one progress line per iteration.

    Returns
    -------
    dict
        The calibration entry: ``duration_s``, ``amplitude`` (µm / µrad),
        ``fitted`` (the free parameters), ``proportion`` (θx:θy of the fit,
        the shape's own and the allowed band; None for the spiral),
        ``amplitude_source``, ``pid_rmse_sim`` and ``pid_rmse_paper`` (µm /
        µrad), ``ratio`` (the residuals sim / paper), ``iterations``.

    Raises
    ------
    ValueError
        On an unknown name, ``max_iter < 1``, or if a PID run saturates,
        diverges or leaves the probe range.
    """
    proportion = shape_proportion(name)  # validates the name
    p = StageParams() if params is None else params
    target = np.array([paper_results()["table3_rmse"][name]["PID"][ax] for ax in AXES]) * 1e-6
    if proportion is None:
        amp = spiral_amplitude()
        check_in_range(make_reference(name, dt=p.dt, amplitude=amp), p)
        a_max = amp
    else:
        a_max = np.asarray(DEFAULT_AMPLITUDE, dtype=float)
        amp = a_max * np.array([1.0, min(1.0, proportion), min(1.0, 1.0 / proportion)])

    def step(x: Shape, m: np.ndarray) -> tuple[Shape, float]:
        duration, amp = x
        new_t, new_a = _step(name, duration, amp, m, target, a_max, proportion)
        moved = max(abs(new_t / duration - 1.0), float(np.max(np.abs(new_a / amp - 1.0))))
        return (new_t, new_a), moved

    def describe(x: Shape) -> str:
        duration, amp = x
        return (f"T = {duration:7.2f} s, amp = {amp[0] * 1e6:6.2f} um {amp[1] * 1e6:6.1f} "
                f"{amp[2] * 1e6:6.1f} urad")

    (duration, amp), m, it = _fixed_point(
        name, (float(DEFAULT_DURATION[name]), amp), lambda x: _pid_rmse(name, *x, p, seeds),
        target, step, tol, max_iter, log, describe, "PID/paper")
    entry: dict[str, Any] = {
        "duration_s": round(duration, 6),
        "amplitude": {k: float(amp[i] / f) for i, (k, f) in enumerate(AMPLITUDE_KEYS)},
        "fitted": (["duration_s"] if proportion is None
                   else ["duration_s", "Z_um", "theta_x_urad", "theta_y_urad"]),
        "amplitude_source": ("the paper: SMC-NDO max errors / their % of the motion, halved"
                             if proportion is None else
                             "fitted, each at most the default amplitude, θx:θy within "
                             f"×{PROPORTION_FACTOR:g} of the shape's proportion"),
        "proportion": (None if proportion is None else {
            "theta_x_over_theta_y": float(amp[1] / amp[2]), "shape": proportion,
            "allowed": [proportion / PROPORTION_FACTOR, proportion * PROPORTION_FACTOR]}),
        "pid_rmse_sim": {ax: float(m[i] * DISPLAY_SCALE) for i, ax in enumerate(AXES)},
        "pid_rmse_paper": {ax: float(target[i] * DISPLAY_SCALE) for i, ax in enumerate(AXES)},
        "ratio": {ax: float(m[i] / target[i]) for i, ax in enumerate(AXES)},
        "iterations": it,
    }
    return entry


def _pid_hysteresis(frequency: float, params: StageParams, seed: int) -> np.ndarray:
    """PID closed-loop hysteresis [%] per axis of the sine at ``frequency``, shape (3,)."""
    ref = make_reference("sine", dt=params.dt, frequency=frequency, n_cycles=HYSTERESIS_CYCLES)
    r = simulate(ref, make_controller("pid", dt=params.dt), params, seed=seed)
    s = ref.metric_start
    return np.array([hysteresis_pct(ref.pos[s:, j], r.q_meas[s:, j]) for j in range(3)])


def calibrate_hysteresis(params: StageParams | None = None,
                         seed: int = CALIBRATION_NOISE_SEEDS[0], tol: float = TOL,
                         max_iter: int = 8, log: Log | None = None) -> dict[str, Any]:
    """Fit the hysteresis sine's one frequency to the paper's PID hysteresis row.

    Parameters
    ----------
    params : StageParams, optional
        Plant (default ``StageParams()``).
    seed : int
        Sensor-noise seed of the PID runs.
    tol : float
        Stop when a step changes the frequency by less than this relative amount.
    max_iter : int
        Maximum number of PID runs, >= 1.
    log : callable, optional
        Receives one progress line per iteration.

    Returns
    -------
    dict
        ``frequency_hz``, ``n_cycles``, ``pid_pct_sim``, ``pid_pct_paper``,
        ``ratio`` (sim / paper per axis), ``iterations``, ``seed``.
    """
    p = StageParams() if params is None else params
    target = np.array([paper_results()["hysteresis_max_pct"]["PID"][ax] for ax in AXES])

    def step(f: float, m: np.ndarray) -> tuple[float, float]:
        new_f = float(np.clip(f * np.exp(np.mean(np.log(target / m))), *FREQUENCY_RANGE))
        return new_f, abs(new_f / f - 1.0)

    f, m, it = _fixed_point("sine", FIRST_FREQUENCY, lambda f: _pid_hysteresis(f, p, seed),
                            target, step, tol, max_iter, log, lambda f: f"f = {f:.5f} Hz",
                            "PID hysteresis sim/paper")
    return {
        "frequency_hz": round(f, 8),
        "n_cycles": HYSTERESIS_CYCLES,
        "pid_pct_sim": {ax: float(m[i]) for i, ax in enumerate(AXES)},
        "pid_pct_paper": {ax: float(target[i]) for i, ax in enumerate(AXES)},
        "ratio": {ax: float(m[i] / target[i]) for i, ax in enumerate(AXES)},
        "iterations": it,
        "seed": int(seed),
    }


def check_calibration_references(references: Sequence[str]) -> list[str]:
    """Check the references of a calibration: evaluation names, at least one, no repeat.

    Raises
    ------
    ValueError
        ``"unknown reference 'x'; allowed: star, logo, spiral"``, or an empty
        or repeating list.
    """
    names = list(references)
    allowed = ", ".join(EVALUATION_NAMES)
    for name in names:
        if name not in EVALUATION_NAMES:
            raise ValueError(f"unknown reference {name!r}; allowed: {allowed}")
    if not names:
        raise ValueError(f"no references given; allowed: {allowed}")
    if len(set(names)) != len(names):
        raise ValueError(f"references {names} repeat; give each of {allowed} at most once")
    return names


def calibrate(params: StageParams | None = None,
              references: Sequence[str] = EVALUATION_NAMES,
              seeds: Sequence[int] = CALIBRATION_NOISE_SEEDS, tol: float = TOL,
              max_iter: int = 15, log: Log | None = None) -> dict[str, Any]:
    """Calibrate the evaluation references and the hysteresis sine; return the file's content.

    Parameters
    ----------
    params : StageParams, optional
        Plant (default ``StageParams()``); recorded by its hash.
    references : sequence of str
        Evaluation references to calibrate (non-empty, no repeats).
    seeds : sequence of int
        Noise seeds of the fit (default
        :data:`~ztt_env.calibration.CALIBRATION_NOISE_SEEDS`); the hysteresis
        fit uses the first.
    tol, max_iter, log
        As :func:`calibrate_reference`.

    Returns
    -------
    dict
        Ready for :func:`write_calibration` (``format_version``,
        ``calibration_id``, ``references``, ``hysteresis``, provenance).
    """
    p = StageParams() if params is None else params
    names = check_calibration_references(references)
    seed_list = [int(s) for s in seeds]
    if not seed_list:
        raise ValueError("seeds must hold at least one noise seed")
    refs = {name: calibrate_reference(name, p, seed_list, tol, max_iter, log) for name in names}
    hyst = calibrate_hysteresis(p, seed_list[0], tol, log=log)
    body = json.dumps({"references": refs, "hysteresis": hyst}, sort_keys=True).encode()
    return {
        "format_version": CALIBRATION_FORMAT_VERSION,
        "calibration_id": f"cal{CALIBRATION_FORMAT_VERSION}-"
                          f"{hashlib.sha256(body).hexdigest()[:10]}",
        "created": _dt.date.today().isoformat(),
        "ztt_version": __version__,
        "fitted_to": ("Table 3 PID row (measured-pose RMSE) and the PID hysteresis row only; "
                      "SMC and SMC-NDO are predictions"),
        "method": ("spiral: duration only (amplitudes the paper's); star, logo: duration and "
                   "per-axis amplitudes with θx:θy within ×3 of the shape's proportion; "
                   "hysteresis: one sine frequency; least squares in log(sim/paper), "
                   "fixed point on the PID error's speed dependence"),
        "tolerance": tol,
        "noise_seeds": seed_list,
        "plant_sha256": plant_sha256(p),
        "references": refs,
        "hysteresis": hyst,
    }


def write_calibration(data: dict[str, Any], out_dir: str | Path) -> Path:
    """Write a calibration as ``out_dir/calibration.json`` (atomically); return the path."""
    return write_json_atomic(Path(out_dir) / CALIBRATION_FILE, data)
