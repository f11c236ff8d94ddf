"""ILC on many plants of one design (:func:`learn_and_evaluate`, the scoreboard's ILC row)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from baselines.ilc.design import TEST_SEEDS, ILCDesign
from baselines.ilc.identification import identification_runs, identify_closed_loop
from baselines.ilc.learning_filter import LearningFilter, learning_filter
from baselines.ilc.runs import rows_of, run_batch
from ztt_env import StageParams
from ztt_env.loop.controller import Controller
from ztt_env.references import Reference
from ztt_env.validation import check_int, check_number


@dataclass(frozen=True, eq=False)
class ILCBatchResult:
    """What :func:`learn_and_evaluate` measured: the evaluation runs and the trials behind them.

    The first five attributes are those of :class:`baselines.BatchResult`: the
    metrics of the evaluation runs, against the original reference.

    Attributes
    ----------
    rmse_true, rmse_measured : numpy.ndarray, shape (n_runs, 3)
        True- and measured-pose RMSE of each evaluation run [m, rad].
    saturation_count, probe_out_count : numpy.ndarray of int, shape (n_runs,)
        Samples with an amplifier clipped / a probe out of range, in the evaluation run.
    diverged : numpy.ndarray of bool, shape (n_runs,)
    trial_rmse_measured, trial_rmse_true : numpy.ndarray, shape (n_runs, trials + 1, 3)
        The trials of the plant a run learned on [m, rad]; row 0 is the base
        alone; NaN for trials not run (that plant stopped learning). Nothing
        is chosen on the true RMSE; it is recorded for the reports.
    trials_run : numpy.ndarray of int, shape (n_runs,)
        Learning trials that plant passed (``trials`` unless it stopped).
    kept_trial : numpy.ndarray of int, shape (n_runs,)
        The trial whose inputs the evaluation run plays (0: the base alone).
    learned_on : numpy.ndarray of int, shape (n_runs,)
        The run whose plant the feed-forward was learned on.
    filter : LearningFilter
        The learning filter, designed once on the design plant.
    simulated_runs : int
        Closed-loop runs simulated: identification, trials and evaluation.
    """

    rmse_true: np.ndarray
    rmse_measured: np.ndarray
    saturation_count: np.ndarray
    probe_out_count: np.ndarray
    diverged: np.ndarray
    trial_rmse_measured: np.ndarray
    trial_rmse_true: np.ndarray
    trials_run: np.ndarray
    kept_trial: np.ndarray
    learned_on: np.ndarray
    filter: LearningFilter
    simulated_runs: int

    def step_ratios(self) -> np.ndarray:
        """Return each trial's measured RMSE over the previous one's, shape (n_runs, trials, 3)."""
        return self.trial_rmse_measured[:, 1:] / self.trial_rmse_measured[:, :-1]


def learning_runs(plants: Sequence[StageParams]) -> np.ndarray:
    """Return, per run, the index of the run whose plant it learns on.

    Runs that share a plant learn once, on the first run of that plant. A
    plant without sensor noise and ADC that is another run's plant with them
    switched off plays that plant's feed-forward: it is the same stage run
    without the sensor (the scoreboard's noise-free runs). Any other plant
    learns on its own.

    Parameters
    ----------
    plants : sequence of StageParams

    Returns
    -------
    numpy.ndarray of int64, shape (len(plants),)
    """
    first: dict[StageParams, int] = {}
    for i, p in enumerate(plants):
        first.setdefault(p, i)
    quiet = {p.replace(sensor_noise=False, quantization=False): i for p, i in first.items()
             if p.sensor_noise or p.quantization}
    return np.array([quiet[p] if not (p.sensor_noise or p.quantization) and p in quiet
                     else first[p] for p in plants], dtype=np.int64)


def learn_and_evaluate(reference: Reference, controller: Controller,
                       plants: Sequence[StageParams], seeds: Sequence[int], *,
                       trials: int = 10,
                       training_seeds: np.ndarray | Sequence[Sequence[int]],
                       design: ILCDesign | None = None,
                       identification_seeds: Sequence[int] | None = None,
                       design_plant: StageParams | None = None,
                       step_limit: float = 1.05) -> ILCBatchResult:
    """Learn a feed-forward on every plant over ``controller``, then run it once per run.

    What a practitioner does with several stages of one design: the closed
    loop is identified and the learning filter designed once, on the design
    plant (:func:`identify_closed_loop`, :func:`learning_filter`: 52 runs with
    the default design); then every distinct plant runs its own trials with
    that filter, all plants in one compiled batch per trial. On each plant,
    learning stops at the first trial whose measured score (the mean over the
    axes of its measured RMSE over the base trial's) exceeds ``step_limit``
    times the previous trial's, or that diverges; that plant then keeps its
    trial with the lowest measured score so far. A plant that passes every
    trial keeps the last, as :func:`learn_ilc` does. Finally run ``i`` plays
    its plant's feed-forward once with the noise seed ``seeds[i]`` (one batch).

    Parameters
    ----------
    reference : Reference
        The trajectory to learn.
    controller : Controller
        The base (any :mod:`baselines` controller, any gains).
    plants : sequence of StageParams, length n_runs
        Plant of each evaluation run; which runs learn together:
        :func:`learning_runs`.
    seeds : sequence of int, length n_runs
        Noise seed of each evaluation run.
    trials : int
        Learning trials after the base trial, >= 1 (replaces ``design.trials``).
    training_seeds : array_like of int, shape (n_runs, trials + 1)
        Noise seeds of trials 0 … ``trials``; a plant uses the row of the run
        it learns on. None may be in :data:`TEST_SEEDS` or in ``seeds``.
    design : ILCDesign, optional
        Default ``ILCDesign()``.
    identification_seeds : sequence of int, optional
        For :func:`identify_closed_loop` (default ``IDENTIFICATION_SEED_BASE + k``).
    design_plant : StageParams, optional
        Where the loop is identified and the filter designed (default the
        plant of the first run).
    step_limit : float
        Largest measured score of a trial over the previous trial's before a
        plant stops learning, >= 1. Default 1.05.

    Returns
    -------
    ILCBatchResult

    Raises
    ------
    ValueError
        In one line naming the argument: lengths that differ, training seeds
        of the wrong shape or among the test or evaluation seeds, ``trials <
        1``, ``step_limit < 1``.
    """
    plants = list(plants)
    n_runs = len(plants)
    seeds, trials, step_limit, design, ts = _checked(plants, seeds, trials, training_seeds,
                                                     design, step_limit)
    learned_on = learning_runs(plants)
    learners = np.unique(learned_on)
    model = identify_closed_loop(reference, controller,
                                 plants[int(learners[0])] if design_plant is None
                                 else design_plant, design=design, seeds=identification_seeds)
    filt = learning_filter(model, design)
    x, rm, rt, passed, kept, trial_runs = _learn(reference, controller,
                                                 [plants[int(i)] for i in learners],
                                                 ts[learners], design, filt, step_limit)
    plant_of = np.searchsorted(learners, learned_on)
    ev = run_batch(reference, controller, plants, seeds, rows_of(x, plant_of), design.paths)
    runs = identification_runs(design) + trial_runs + n_runs
    return ILCBatchResult(ev.rmse_true, ev.rmse_measured, ev.saturation_count,
                          ev.probe_out_count, ev.diverged, rm[plant_of], rt[plant_of],
                          passed[plant_of], kept[plant_of], learned_on, filt, runs)


def _checked(plants: list[StageParams], seeds: Sequence[int], trials: int,
             training_seeds: np.ndarray | Sequence[Sequence[int]], design: ILCDesign | None,
             step_limit: float) -> tuple[list[int], int, float, ILCDesign, np.ndarray]:
    """Check the arguments of :func:`learn_and_evaluate`; return them as it uses them."""
    n_runs = len(plants)
    if n_runs < 1:
        raise ValueError("plants must not be empty")
    if len(seeds) != n_runs:
        raise ValueError(f"seeds has {len(seeds)} entries for {n_runs} plants")
    seeds = [check_int(f"seeds[{i}]", s, 0) for i, s in enumerate(seeds)]
    trials = check_int("trials", trials, 1)
    step_limit = check_number("step_limit", step_limit, 1.0)
    design = (ILCDesign() if design is None else design).replace(trials=trials)
    ts = np.asarray(training_seeds)
    if ts.shape != (n_runs, trials + 1) or not np.issubdtype(ts.dtype, np.integer):
        raise ValueError(f"training_seeds must be integers of shape ({n_runs}, {trials + 1}) "
                         f"(runs x trials 0..{trials}), got shape {ts.shape}")
    clash = sorted(set(ts.ravel().tolist()) & (set(seeds) | set(TEST_SEEDS)))
    if clash:
        raise ValueError(f"training_seeds contains evaluation or test noise seeds {clash[:5]}; "
                         "ILC never learns on the seeds it is evaluated on")
    return seeds, trials, step_limit, design, ts


def _learn(reference: Reference, controller: Controller, lplants: list[StageParams],
           ts: np.ndarray, design: ILCDesign, filt: LearningFilter, step_limit: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Run the trials of every learning plant, one compiled batch per trial.

    Parameters
    ----------
    lplants : list of StageParams
        The distinct plants that learn.
    ts : numpy.ndarray of int, shape (len(lplants), design.trials + 1)
        Each plant's noise seed of every trial.

    Returns
    -------
    tuple
        The kept inputs (n_learn, n_steps, n_in); the measured and true RMSE
        of every trial (n_learn, trials + 1, 3; NaN: not run); the last trial
        passed and the trial kept per plant; the runs made.
    """
    n_learn, n, nt = len(lplants), reference.n_steps, design.trials + 1
    x = np.zeros((n_learn, n, design.n_inputs))  # the inputs of the next trial, then the kept
    best_x = np.zeros_like(x)
    rm, rt = np.full((n_learn, nt, 3), np.nan), np.full((n_learn, nt, 3), np.nan)
    score = np.full((n_learn, nt), np.nan)
    best = np.zeros(n_learn, dtype=np.int64)
    kept = np.zeros(n_learn, dtype=np.int64)
    passed = np.zeros(n_learn, dtype=np.int64)
    active = np.arange(n_learn)
    runs = 0
    for j in range(nt):
        res = run_batch(reference, controller, [lplants[k] for k in active],
                        ts[active, j], rows_of(x, active), design.paths,
                        errors=j < nt - 1)
        runs += len(active)
        rm[active, j], rt[active, j] = res.rmse_measured, res.rmse_true
        score[active, j] = np.mean(res.rmse_measured
                                   / np.maximum(rm[active, 0], np.finfo(float).tiny), axis=1)
        going = []
        for a, k in enumerate(active):
            if res.diverged[a] or (j > 0 and not score[k, j] <= step_limit * score[k, j - 1]):
                kept[k] = best[k]  # stopped: the best trial so far by measured score
                x[k] = best_x[k]
                continue
            passed[k] = j
            kept[k] = j
            if j == nt - 1:
                continue
            if score[k, j] < score[k, best[k]]:
                best[k] = j
                best_x[k] = x[k]
            if res.error is None:
                raise RuntimeError("the batch returned no errors")
            x[k] = filt.update(x[k], res.error[a])
            going.append(k)
        del res
        active = np.asarray(going, dtype=np.int64)
        if not len(active):
            break
    return x, rm, rt, passed, kept, runs
