"""``ztt calibrate``: fit each evaluation reference's duration and amplitudes to Table 3's PID row.

Only the PID row is used, and only reference parameters move: one duration
per reference and its three per-axis amplitudes, each amplitude at most the
shape's default (:data:`~ztt_env.references.DEFAULT_AMPLITUDE`, which keeps
every probe inside its range). The SMC and SMC-NDO rows of the benchmark are
then predictions.

Method. Under PID the tracking error is dominated by the integral loop's lag,
so the RMSE of axis ``j`` grows with its speed ``a_j / T`` (amplitude over
duration). From a run at ``(T, a)`` giving RMSE ``m_j``, the speed that would
give the paper's ``r_j`` is ``v_j = (a_j / T) · r_j / m_j``; the longest
duration at which every axis can reach its speed without exceeding its
maximum amplitude is ``T = min_j a_max_j / v_j``, and then ``a_j = v_j T``.
This fixed-point step is repeated (it also absorbs the noise floor and the
cross-axis coupling) until every PID cell is within ``tol`` of the paper or
``max_iter`` runs are spent; the best iterate is kept.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines import make_controller, simulate_batch
from ztt.experiments.files import write_text_atomic
from ztt_env import StageParams, __version__
from ztt_env.calibration import AMPLITUDE_KEYS, CALIBRATION_FORMAT_VERSION, plant_sha256
from ztt_env.paper import AXES, paper_results
from ztt_env.references import (
    DEFAULT_AMPLITUDE,
    DEFAULT_DURATION,
    EVALUATION_NAMES,
    make_reference,
)

__all__ = ["calibrate", "calibrate_reference", "write_calibration"]

#: Duration bounds of a calibrated reference [s] (keeps ``ztt bench`` fast).
DURATION_RANGE = (2.0, 200.0)


def _pid_rmse(name: str, duration: float, amp: np.ndarray, params: StageParams,
              seed: int) -> np.ndarray:
    ref = make_reference(name, dt=params.dt, duration=duration, amplitude=amp)
    out = simulate_batch(ref, make_controller("pid", dt=params.dt), params, seeds=[seed])
    if out.diverged[0] or out.probe_out_count[0] or out.saturation_count[0]:
        raise ValueError(f"PID run of {name!r} at duration {duration:.3g} s, amplitude "
                           f"{amp.tolist()} diverged, saturated or left the probe range")
    return out.rmse_measured[0]


def calibrate_reference(name: str, params: StageParams | None = None, seed: int = 0,
                        tol: float = 0.02, max_iter: int = 12,
                        log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Fit one reference's duration and amplitudes to the paper's PID RMSEs.

    Parameters
    ----------
    name : str
        One of :data:`~ztt_env.references.EVALUATION_NAMES`.
    params : StageParams, optional
        Plant (default ``StageParams()``).
    seed : int
        Sensor-noise seed of the PID runs.
    tol : float
        Stop when every axis's ``|sim / paper - 1| <= tol``.
    max_iter : int
        Maximum number of PID runs.
    log : callable, optional
        Receives one progress line per iteration.

    Raises
    ------
    ValueError
        On an unknown name, or if a PID run saturates, diverges or leaves the
        probe range (the plant cannot run that reference under PID).

    Returns
    -------
    dict
        The calibration entry: ``duration_s``, ``amplitude`` (µm / µrad),
        ``pid_rmse_sim`` and ``pid_rmse_paper`` (µm / µrad), ``ratio``,
        ``iterations``.
    """
    if name not in EVALUATION_NAMES:
        raise ValueError(f"unknown evaluation reference {name!r}; allowed: "
                         f"{list(EVALUATION_NAMES)}")
    p = StageParams() if params is None else params
    target = np.array([paper_results()["table3_rmse"][name]["PID"][ax] for ax in AXES]) * 1e-6
    a_max = np.asarray(DEFAULT_AMPLITUDE, dtype=float)
    duration, amp = float(DEFAULT_DURATION[name]), a_max.copy()
    best: tuple[float, float, np.ndarray, np.ndarray] | None = None
    it = 0
    for it in range(1, max_iter + 1):
        m = _pid_rmse(name, duration, amp, p, seed)
        err = float(np.max(np.abs(np.log(m / target))))
        if best is None or err < best[0]:
            best = (err, duration, amp.copy(), m)
        if log is not None:
            log(f"  {name:7s} iter {it:2d}: T = {duration:7.2f} s, "
                f"amp = {amp[0] * 1e6:6.2f} um {amp[1] * 1e6:6.1f} {amp[2] * 1e6:6.1f} urad, "
                f"PID/paper = " + " ".join(f"{x:5.3f}" for x in m / target))
        if np.all(np.abs(m / target - 1.0) <= tol):
            break
        speed = amp / duration * target / m
        new_t = float(np.clip(np.min(a_max / speed), *DURATION_RANGE))
        amp = np.minimum(speed * new_t, a_max)
        duration = new_t
    assert best is not None
    _, duration, amp, m = best
    return {
        "duration_s": round(duration, 6),
        "amplitude": {k: float(amp[i] / f) for i, (k, f) in enumerate(AMPLITUDE_KEYS)},
        "pid_rmse_sim": {ax: float(m[i] * 1e6) for i, ax in enumerate(AXES)},
        "pid_rmse_paper": {ax: float(target[i] * 1e6) for i, ax in enumerate(AXES)},
        "ratio": {ax: float(m[i] / target[i]) for i, ax in enumerate(AXES)},
        "iterations": it,
    }


def calibrate(params: StageParams | None = None, seed: int = 0,
              references: Sequence[str] = EVALUATION_NAMES, tol: float = 0.02,
              max_iter: int = 12, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Calibrate every evaluation reference and return the calibration file's content.

    Parameters
    ----------
    params : StageParams, optional
        Plant (default ``StageParams()``); recorded by its hash.
    seed : int
        Noise seed.
    references : sequence of str
        Evaluation references to calibrate.
    tol, max_iter, log
        As :func:`calibrate_reference`.

    Returns
    -------
    dict
        Ready for :func:`write_calibration` (``format_version``,
        ``calibration_id``, ``references``, provenance fields).
    """
    p = StageParams() if params is None else params
    names = list(references)
    if not names or len(set(names)) != len(names):
        raise ValueError(f"references={names!r} must be a non-empty list without repeats, "
                         f"from {list(EVALUATION_NAMES)}")
    refs = {name: calibrate_reference(name, p, seed, tol, max_iter, log) for name in names}
    body = json.dumps(refs, sort_keys=True).encode()
    return {
        "format_version": CALIBRATION_FORMAT_VERSION,
        "calibration_id": f"cal{CALIBRATION_FORMAT_VERSION}-"
                          f"{hashlib.sha256(body).hexdigest()[:10]}",
        "created": _dt.date.today().isoformat(),
        "ztt_version": __version__,
        "fitted_to": "Table 3 PID row (measured-pose RMSE) only; SMC and SMC-NDO are predictions",
        "method": ("per reference: one duration and three per-axis amplitudes (each at most "
                   "the default amplitude, inside the probe range), fixed-point on PID speed"),
        "tolerance": tol,
        "seed": seed,
        "plant_sha256": plant_sha256(p),
        "references": refs,
    }


def write_calibration(data: dict[str, Any], path: str | Path) -> Path:
    """Write a calibration to ``path`` (JSON, atomically) and return the path."""
    return write_text_atomic(path, json.dumps(data, indent=2) + "\n")
