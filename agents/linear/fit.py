"""The in-loop Gauss-Newton fit of a linear residual law, run in the compiled loop.

The law is :class:`baselines.LinearResidual`: per axis ``k``,
``u_res,k = s_k · squash(θ_k · x_k)`` over that axis's measured error,
velocity estimate, base effort, NDO estimate (bases with an NDO), optionally the
nominal inverse-hysteresis feed-forward split into its high- and low-passed parts, and
reference lookahead. It feeds the measured error back, so the closed loop's
response to a weight depends on all the weights, and the fit runs in the
loop:

1. On training curves (``random`` references of the train split,
   docs/model.md §7) and training plants, run the base alone; each curve and
   axis counts by its error relative to the base's (``1 / mean(e_base²)``),
   as the §7 score counts it.
2. Each Gauss-Newton step perturbs each weight in turn by
   :data:`agents.least_squares.LOOKAHEAD_STEP` (lookahead weights) or
   :data:`agents.least_squares.FEEDBACK_STEP` (the fed-back ones, whose loop
   is far more sensitive) divided by its input's RMS on the base runs, runs
   every curve with the same sensor noise (common random numbers, so the
   differences are the law's effect and not the noise's), and solves the
   Levenberg-Marquardt-damped (:data:`agents.least_squares.LM_DAMPING`)
   least-squares problem for the step.
3. A line search over :data:`agents.least_squares.LINE_SEARCH` fractions of
   the step keeps the best one if it lowers the objective; else the fit stops.

With the hysteresis inputs the fit starts at the nominal inverse (the full
feed-forward correction, every other weight 0) if that lowers the training
objective below the base's, else at 0: the correction needs large weights
along a direction the damped steps from 0 move along slowly.

Every run is a compiled closed-loop batch (:class:`ztt_env.loop.LoopBatch`,
one batch per curve with one member per weight set), so the fit needs no
env, no torch, and its cost is the loop's: about ``(n_weights + 4) ·
n_curves`` runs per step. Everything here uses training curves and plants
only; validation curves judge the result.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.hyper import INIT_ITERS
from agents.least_squares import (
    FEEDBACK_STEP,
    LINE_SEARCH,
    LOOKAHEAD_STEP,
    error_ratio,
    gauss_newton_step,
    relative_weights,
)
from baselines.linear_residual import LinearResidual
from ztt_env.loop import LoopBatch
from ztt_env.loop import kernels as K
from ztt_env.loop.controller import Controller
from ztt_env.loop.features import EFFORT_SCALE, ERROR_SCALE, LOOKAHEAD_SCALE, VEL_SCALE
from ztt_env.params import StageParams
from ztt_env.plant.api import resolve_seeds
from ztt_env.references import Reference
from ztt_env.validation import check_int

__all__ = ["LinearFit", "fit_linear_residual", "PROGRESS_EVERY_S"]

#: Seconds between two progress lines within a step of the fit [s].
PROGRESS_EVERY_S = 10.0

# input slots of the law's weights (baselines.linear_residual): error, velocity, base
# effort, NDO estimate, bias, then the lookahead
_ERR, _VEL, _UB, _DH, _N_FIXED = 0, 1, 2, 3, 5


@dataclass
class LinearFit:
    """The fitted law and how it was fitted.

    Attributes
    ----------
    law : LinearResidual
    ratio : list of list of float
        Per step kept (0: the base alone), per axis, the RMS over the
        training curves of the error relative to the base's.
    n_curves : int
    wall_s : float
        Time the fit took [s].
    steps : list of str
        What each kept step was.
    """

    law: LinearResidual
    ratio: list[list[float]] = field(default_factory=list)
    n_curves: int = 0
    wall_s: float = 0.0
    steps: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-serialisable record (the law and the fit's history)."""
        return {"law": self.law.to_dict(), "ratio": self.ratio, "n_curves": self.n_curves,
                "wall_s": self.wall_s, "steps": self.steps}


class _Runs:
    """Training curves, plants and noise seeds, run in the compiled loop with laws of weights."""

    def __init__(self, base: Controller, refs: Sequence[Reference],
                 plants: Sequence[StageParams], seeds: Sequence[int], scale: np.ndarray,
                 lookahead: tuple[int, ...], squash: str, hysteresis: bool) -> None:
        self.base, self.refs, self.plants = base, list(refs), list(plants)
        self.seeds = [int(s) for s in seeds]
        self.scale, self.lookahead, self.squash = scale, lookahead, squash
        self.has_ndo = base.estimates_disturbance
        #: Per axis, the law's input slots the fit weighs (then the hysteresis pair).
        self.slots = [_ERR, _VEL, _UB] + ([_DH] if self.has_ndo else []) + [
            _N_FIXED + m for m in range(len(lookahead))]
        self.n_hyst = 2 if hysteresis else 0
        self.n_in = len(self.slots) + self.n_hyst
        #: Called after each curve's runs with the curve's index (progress lines).
        self.on_curve: Callable[[int], None] = lambda i: None

    def law(self, theta: np.ndarray) -> LinearResidual:
        """Return the law of the parameter vector ``theta`` (3 · n_in,)."""
        t = np.asarray(theta).reshape(3, self.n_in)
        w = np.zeros((3, _N_FIXED + len(self.lookahead)))
        w[:, self.slots] = t[:, :len(self.slots)]
        hw = t[:, len(self.slots):] if self.n_hyst else None
        return LinearResidual(self.base, w, self.scale, self.lookahead, self.squash,
                              hysteresis=hw)

    def inverse_start(self) -> np.ndarray:
        """Return the parameters (3 · n_in,) of the nominal inverse-hysteresis feed-forward alone.

        The full correction ``f`` per axis, within the law's bound: weight
        ``U / s`` on ``f − f̄``, and on ``f̄`` too unless the base's NDO supplies
        that slow part (:class:`baselines.LinearResidual`); every other weight 0.
        """
        t = np.zeros((3, self.n_in))
        full = EFFORT_SCALE / np.maximum(self.scale, 1e-300)
        t[:, len(self.slots)] = full
        if not self.has_ndo:
            t[:, len(self.slots) + 1] = full
        return t.reshape(-1)

    def is_feedforward(self) -> np.ndarray:
        """Per weight (3 · n_in,), whether its input is a function of the reference alone."""
        per_axis = [s >= _N_FIXED for s in self.slots] + [True] * self.n_hyst
        return np.tile(per_axis, 3)

    def run(self, i: int, ctrls: Sequence[Controller]) -> list[dict[str, np.ndarray]]:
        """Run curve ``i`` once per controller (same plant and noise); recorded arrays."""
        ref, m = self.refs[i], len(ctrls)
        batch = LoopBatch([self.plants[i]] * m, list(ctrls),
                          np.repeat(resolve_seeds(self.seeds[i], 1), m))
        pos, vel, acc = (np.ascontiguousarray(np.asarray(a)[None])
                         for a in (ref.pos, ref.vel, ref.acc))
        zeros = np.zeros(m, dtype=np.int64)
        rec = batch.run(pos, vel, acc, zeros, zeros, ref.n_steps, np.zeros((m, 0, 3)),
                        np.full(m, ref.metric_start, dtype=np.int64), record=True)
        if rec is None:
            raise RuntimeError("LoopBatch.run(record=True) recorded nothing")
        rec["diverged"] = batch.acc[:, K.A_DIVERGED] != 0.0
        return [{k: v[j] for k, v in rec.items()} for j in range(m)]

    def error(self, i: int, out: dict[str, np.ndarray]) -> np.ndarray:
        """Return the true-pose error of a run of curve ``i`` over its metric window.

        Shape (n, 3) [SI]; inf if the run diverged.
        """
        ref = self.refs[i]
        e = (out["q_true"] - ref.pos)[ref.metric_start:]
        return np.full_like(e, np.inf) if bool(out["diverged"]) else e

    def errors(self, thetas: Sequence[np.ndarray]) -> list[list[np.ndarray]]:
        """Per parameter set, the error of every curve."""
        laws = [self.law(t) for t in thetas]
        per_curve = []
        for i in range(len(self.refs)):
            per_curve.append([self.error(i, o) for o in self.run(i, laws)])
            self.on_curve(i)
        return [[per_curve[i][j] for i in range(len(self.refs))] for j in range(len(laws))]

    def curve_by_curve(self, thetas: Sequence[np.ndarray],
                       take: Callable[[int, list[np.ndarray]], None]) -> None:
        """Run every curve once per parameter set; ``take(i, errors)`` after curve ``i``."""
        laws = [self.law(t) for t in thetas]
        for i in range(len(self.refs)):
            take(i, [self.error(i, o) for o in self.run(i, laws)])
            self.on_curve(i)

    def input_rms(self, base_runs: list[dict[str, np.ndarray]]) -> np.ndarray:
        """RMS of each weighed input on the base runs, normalised as the law sees it (3 · n_in,).

        The velocity estimate's RMS is taken as the reference velocity's (the
        estimate is not recorded; this sets only the size of a finite difference).
        """
        sq = np.zeros((3, _N_FIXED + len(self.lookahead)))
        n = 0
        for ref, out in zip(self.refs, base_runs, strict=True):
            w = slice(ref.metric_start, None)
            sq[:, _ERR] += np.sum(((out["q_meas"] - ref.pos)[w] / ERROR_SCALE) ** 2, axis=0)
            sq[:, _VEL] += np.sum((ref.vel[w] / VEL_SCALE) ** 2, axis=0)
            sq[:, _UB] += np.sum((out["effort"][w] / EFFORT_SCALE) ** 2, axis=0)
            sq[:, _DH] += np.sum((out["d_hat"][w] / EFFORT_SCALE) ** 2, axis=0)
            last = ref.n_steps - 1
            ks = np.arange(ref.metric_start, ref.n_steps)
            for m, t in enumerate(self.lookahead):
                d = (ref.pos[np.minimum(ks + t, last)] - ref.pos[ks]) / LOOKAHEAD_SCALE
                sq[:, _N_FIXED + m] += np.sum(d * d, axis=0)
            n += ref.n_steps - ref.metric_start
        cols = [sq[:, self.slots]]
        if self.n_hyst:  # the hysteresis features: a function of the reference alone
            law = self.law(np.zeros(3 * self.n_in))  # the features do not depend on weights
            hq = np.zeros((3, 2))
            for ref in self.refs:
                f = law.hysteresis_series(ref.pos)[ref.metric_start:].reshape(-1, 2, 3)
                hq += np.sum((f / EFFORT_SCALE[None, None, :]) ** 2, axis=0).T
            cols.append(hq)
        return np.sqrt(np.concatenate(cols, axis=1) / max(n, 1)).reshape(-1)


def _base_errors(runs: _Runs, base: Controller, n: int,
                 heartbeat: Callable[[int], None]) -> tuple[list[Any], list[np.ndarray]]:
    """Run the base alone on the ``n`` training curves; return its runs and errors.

    Raises
    ------
    ValueError
        If the base diverges on a curve (the residual cannot be fitted on it).
    """
    base_runs = []
    for i in range(n):
        base_runs.append(runs.run(i, [base])[0])
        heartbeat(i)
    errs = [runs.error(i, o) for i, o in enumerate(base_runs)]
    for i, e in enumerate(errs):
        if not np.all(np.isfinite(e)):
            raise ValueError(f"the base controller diverged on training curve {i}: the linear "
                             "residual cannot be fitted on it")
    return base_runs, errs


def fit_linear_residual(base: Controller, refs: Sequence[Reference],
                        plants: Sequence[StageParams], seeds: Sequence[int], *,
                        scale: Any, lookahead: Sequence[int], squash: str = "tanh",
                        iters: int = INIT_ITERS, hysteresis: bool = False,
                        log: Callable[[str], None] | None = None) -> LinearFit:
    """Fit a :class:`baselines.LinearResidual` over ``base`` in the loop (module docstring).

    Parameters
    ----------
    base : Controller
        The base controller (its gains stay as they are).
    refs, plants, seeds : sequence
        Per training curve: the reference, the plant and the sensor-noise seed.
    scale : float or 3 floats
        Bound of the residual per axis [effort units].
    lookahead : sequence of int
        Offsets of the law's lookahead samples [plant samples].
    squash : {"tanh", "clip"}
    iters : int
        Gauss-Newton steps after the first one from zero, >= 0.
    hysteresis : bool
        Also fit the weights of the nominal inverse-hysteresis feed-forward
        split into its high- and low-passed parts (:class:`baselines.LinearResidual`).
    log : callable, optional
        Receives one line per step, with the step's number out of the total.

    Returns
    -------
    LinearFit

    Raises
    ------
    ValueError
        If the base diverges on a training curve, or the inputs are inconsistent.
    """
    iters = check_int("iters", iters, lo=0)
    if not (len(refs) == len(plants) == len(seeds)) or not refs:
        raise ValueError(f"got {len(refs)} curves, {len(plants)} plants and {len(seeds)} "
                         "seeds; give one of each per training curve")
    say = log or (lambda line: None)
    t0 = time.perf_counter()
    runs = _Runs(base, refs, plants, seeds, np.asarray(scale, dtype=float),
                 tuple(int(x) for x in lookahead), squash, bool(hysteresis))
    phase = ["the base alone"]
    last = [time.perf_counter()]

    def heartbeat(i: int) -> None:  # a line at least every PROGRESS_EVERY_S within a step
        now = time.perf_counter()
        if now - last[0] >= PROGRESS_EVERY_S:
            last[0] = now
            say(f"linear residual: {phase[0]}: curve {i + 1}/{len(refs)} run "
                f"({now - t0:.0f} s)")

    runs.on_curve = heartbeat
    base_runs, errs = _base_errors(runs, base, len(refs), heartbeat)
    weight = relative_weights(errs)
    n_par = 3 * runs.n_in
    rms = runs.input_rms(base_runs)
    live = rms > 0.0  # an input that is always 0 gets no weight
    idx = np.flatnonzero(live)
    is_la = runs.is_feedforward()
    delta = np.where(is_la, LOOKAHEAD_STEP, FEEDBACK_STEP) / np.where(live, rms, 1.0)
    theta = np.zeros(n_par)
    best = error_ratio(errs, weight)
    ratios, names = [best.tolist()], ["base"]
    say(f"linear residual: {len(idx)} weights, {len(refs)} training curves, up to "
        f"{iters + 1} steps of about {(len(idx) + len(LINE_SEARCH)) * len(refs)} runs each")
    if runs.n_hyst:  # start at the nominal inverse if it beats the base on the training curves
        phase[0] = "the nominal inverse-hysteresis start"
        start = runs.inverse_start()
        start_errs = runs.errors([start])[0]
        start_ratio = error_ratio(start_errs, weight)
        if np.mean(start_ratio ** 2) < np.mean(best * best):
            theta, errs, best = start, start_errs, start_ratio
            ratios.append(best.tolist())
            names.append("nominal inverse")
        say(f"linear residual: the nominal inverse-hysteresis feed-forward alone, error "
            f"{np.round(start_ratio, 3).tolist()} of the base: "
            f"{'the start' if names[-1] == 'nominal inverse' else 'not kept, start at 0'}")
    for it in range(iters + 1):
        phase[0] = f"step {it + 1}/{iters + 1}"
        def line_search(thetas: list[np.ndarray], it: int = it) -> list[list[np.ndarray]]:
            phase[0] = f"step {it + 1}/{iters + 1}, line search"
            return runs.errors(thetas)

        trial = gauss_newton_step(line_search, theta, delta, idx, errs, weight,
                                  curve_by_curve=runs.curve_by_curve)
        name = "linear fit" if it == 0 else f"Gauss-Newton step {it}"
        if not np.mean(trial.ratio ** 2) < np.mean(best * best):
            say(f"linear residual: step {it + 1}/{iters + 1} ({name}) does not lower the "
                "error; stop")
            break
        theta, errs, best = trial.theta, trial.errors, trial.ratio
        ratios.append(best.tolist())
        names.append(f"{name} x{trial.fraction}")
        say(f"linear residual: step {it + 1}/{iters + 1} ({name}, x{trial.fraction}), error "
            f"{np.round(best, 3).tolist()} of the base ({time.perf_counter() - t0:.0f} s)")
    return LinearFit(law=runs.law(theta), ratio=ratios, n_curves=len(refs),
                     wall_s=time.perf_counter() - t0, steps=names)
