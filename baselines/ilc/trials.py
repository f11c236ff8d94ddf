"""ILC's trials on one plant (:func:`learn_ilc`) and the learned feed-forward's test runs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from baselines import simulate_batch
from baselines.ilc.design import TEST_SEEDS, TRIAL_SEED_BASE, ILCDesign
from baselines.ilc.identification import ClosedLoopModel, identify_closed_loop
from baselines.ilc.learning_filter import LearningFilter, learning_filter
from baselines.ilc.runs import rmse_of, run_once, split_paths
from baselines.ilc.signals import check_seeds, offset_reference
from ztt_env import StageParams
from ztt_env.loop.controller import Controller
from ztt_env.references import Reference


@dataclass(frozen=True, eq=False)
class ILCResult:
    """What :func:`learn_ilc` learned, and how each trial went.

    Attributes
    ----------
    reference : Reference
        The reference learned.
    controller : str
        Name of the base.
    design : ILCDesign
    inputs : numpy.ndarray, shape (n_steps, n_in)
        The learned feed-forward: the inputs of the last trial run (trial
        ``trials``, or the last one before a divergence), path by path:
        reference offset [m, rad], effort [effort units].
    rmse_measured, rmse_true : numpy.ndarray, shape (trials + 1, 3)
        Measured- and true-pose RMSE of every trial over the reference proper
        [m, rad]; row 0 is the base alone.
    saturation_count : numpy.ndarray of int, shape (trials + 1,)
    diverged : numpy.ndarray of bool, shape (trials + 1,)
        Trials whose run left the divergence guard (learning stops at the first).
    seeds : tuple of int
        Noise seed of every trial.
    model : ClosedLoopModel
    filter : LearningFilter
    """

    reference: Reference
    controller: str
    design: ILCDesign
    inputs: np.ndarray
    rmse_measured: np.ndarray
    rmse_true: np.ndarray
    saturation_count: np.ndarray
    diverged: np.ndarray
    seeds: tuple[int, ...]
    model: ClosedLoopModel
    filter: LearningFilter

    @property
    def offset(self) -> np.ndarray | None:
        """Learned reference offset (n_steps, 3) [m, rad], or None without that path."""
        return split_paths(self.inputs, self.design.paths)[0]

    @property
    def effort(self) -> np.ndarray | None:
        """Learned effort (n_steps, 3) [effort units], or None without that path."""
        return split_paths(self.inputs, self.design.paths)[1]

    def shaped_reference(self) -> Reference:
        """Return the reference the base tracks with the learned offset (``r`` without one)."""
        off = self.offset
        return self.reference if off is None else offset_reference(self.reference, off)

    def step_ratios(self) -> np.ndarray:
        """Return each trial's measured RMSE over the previous one's, shape (trials, 3)."""
        return self.rmse_measured[1:] / self.rmse_measured[:-1]


def learn_ilc(reference: Reference, controller: Controller,
              params: StageParams | None = None, *, design: ILCDesign | None = None,
              seeds: Sequence[int] | None = None,
              identification_seeds: Sequence[int] | None = None,
              model: ClosedLoopModel | None = None) -> ILCResult:
    """Learn a feed-forward for ``reference`` over ``design.trials`` trials.

    Parameters
    ----------
    reference : Reference
    controller : Controller
        The base (any :mod:`baselines` controller).
    params : StageParams, optional
        Plant (default ``StageParams()``).
    design : ILCDesign, optional
        Default ``ILCDesign()``.
    seeds : sequence of int, optional
        Noise seed of each trial, ``trials + 1`` of them, none in :data:`TEST_SEEDS`;
        default ``TRIAL_SEED_BASE + j``.
    identification_seeds : sequence of int, optional
        For :func:`identify_closed_loop` (when ``model`` is not given).
    model : ClosedLoopModel, optional
        An identification of this reference, base and plant to reuse.

    Returns
    -------
    ILCResult
    """
    design = ILCDesign() if design is None else design
    params = StageParams() if params is None else params
    seeds = check_seeds("seeds", range(TRIAL_SEED_BASE, TRIAL_SEED_BASE + design.trials + 1)
                         if seeds is None else seeds, design.trials + 1)
    if model is None:
        model = identify_closed_loop(reference, controller, params, design=design,
                                     seeds=identification_seeds)
    elif model.n_steps != reference.n_steps:
        raise ValueError(f"the model was identified on {model.n_steps} samples, the reference "
                         f"has {reference.n_steps}")
    filt = learning_filter(model, design)
    n, ms = reference.n_steps, reference.metric_start
    x = np.zeros((n, design.n_inputs))
    nt = design.trials + 1
    rm, rt = np.full((nt, 3), np.nan), np.full((nt, 3), np.nan)
    sat = np.zeros(nt, dtype=np.int64)
    div = np.zeros(nt, dtype=bool)
    learned = x
    for j in range(nt):
        res = run_once(reference, x, design.paths, controller, params, seeds[j])
        e = reference.pos - res.q_meas
        rm[j] = rmse_of(e, ms)
        rt[j] = rmse_of(reference.pos - res.q_true, ms)
        sat[j] = res.metrics.saturation_count
        div[j] = res.diverged
        if res.diverged:
            break
        learned = x
        if j < nt - 1:
            x = filt.update(x, e)
    return ILCResult(reference, controller.name, design, learned, rm, rt, sat, div, seeds,
                     model, filt)


@dataclass(frozen=True)
class ILCEvaluation:
    """The learned feed-forward and its base on the same noise seeds (SI, per seed and axis).

    Attributes
    ----------
    seeds : tuple of int
    rmse_measured, rmse_true : numpy.ndarray, shape (n_seeds, 3)
        With the learned feed-forward, against the original reference [m, rad].
    base_rmse_measured, base_rmse_true : numpy.ndarray, shape (n_seeds, 3)
        The base alone.
    saturation_count, base_saturation_count : numpy.ndarray of int, shape (n_seeds,)
    diverged, base_diverged : numpy.ndarray of bool, shape (n_seeds,)
    """

    seeds: tuple[int, ...]
    rmse_measured: np.ndarray
    rmse_true: np.ndarray
    base_rmse_measured: np.ndarray
    base_rmse_true: np.ndarray
    saturation_count: np.ndarray
    base_saturation_count: np.ndarray
    diverged: np.ndarray
    base_diverged: np.ndarray

    @property
    def ratio_true(self) -> np.ndarray:
        """Mean true RMSE over the seeds, ILC over base, per axis (3,)."""
        return self.rmse_true.mean(axis=0) / self.base_rmse_true.mean(axis=0)

    @property
    def ratio_measured(self) -> np.ndarray:
        """Mean measured RMSE over the seeds, ILC over base, per axis (3,)."""
        return self.rmse_measured.mean(axis=0) / self.base_rmse_measured.mean(axis=0)


def evaluate_ilc(result: ILCResult, controller: Controller, params: StageParams | None = None,
                 seeds: Sequence[int] = TEST_SEEDS) -> ILCEvaluation:
    """Run the learned feed-forward and the base alone on ``seeds`` (default the test seeds).

    Parameters
    ----------
    result : ILCResult
    controller : Controller
        The base it was learned over.
    params : StageParams, optional
        Plant (default ``StageParams()``).
    seeds : sequence of int
        Noise seeds (default :data:`TEST_SEEDS`, 0–4).

    Returns
    -------
    ILCEvaluation
        The base runs are one :func:`baselines.simulate_batch` call.
    """
    params = StageParams() if params is None else params
    seeds = tuple(int(s) for s in seeds)
    ref, ms = result.reference, result.reference.metric_start
    rm, rt, sat, div = [], [], [], []
    for s in seeds:
        res = run_once(ref, result.inputs, result.design.paths, controller, params, s)
        rm.append(rmse_of(ref.pos - res.q_meas, ms))
        rt.append(rmse_of(ref.pos - res.q_true, ms))
        sat.append(res.metrics.saturation_count)
        div.append(res.diverged)
    base = simulate_batch(ref, controller, params, seeds=list(seeds))
    return ILCEvaluation(seeds, np.array(rm), np.array(rt), base.rmse_measured,
                         base.rmse_true, np.array(sat), np.asarray(base.saturation_count),
                         np.array(div), np.asarray(base.diverged))

