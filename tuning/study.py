"""A tuning study: batched ask-and-tell workers on a shared storage, then the choice.

:func:`run_worker` joins the study (the storage hands it the next worker
number, which seeds its sampler: :func:`worker_seed`), asks a batch of trials
under the storage lock (never more than the requested total), evaluates them
in one compiled call, and tells them. Trial 0 is the paper's gains. With a
pruner, the batch runs plant by plant in a fixed shuffled order and each trial
reports its per-plant score; pruned trials drop out of the next plants' calls.

The choice among its trials is :mod:`tuning.choice`.
"""

from __future__ import annotations

import math
import os
import socket
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from baselines.evaluate import Evaluation
from tuning.objective import (
    BANDS,
    Objective,
    Outcome,
    ReferenceSet,
    Stopped,
    reference_set,
    validation_plant_seed,
)
from tuning.samplers import (
    BOUND_SAMPLERS,
    CONSTRAINT_NAME,
    MULTI_OBJECTIVE_SAMPLERS,
    PRUNERS,
    SAMPLERS,
    TPE_MAX_BELOW,
    VIOLATIONS,
    default_pruner,
    is_feasible,
    make_pruner,
    make_sampler,
    supports_constraints,
)
from tuning.space import SearchSpace, default_space
from tuning.storage import MAX_CALL_S, REASON_ATTR, WORKER_ATTR, StorageHandle
from ztt_env.params import StageParams
from ztt_env.protocol import MAX_SEED, training_plants
from ztt_env.validation import check_int, check_number

__all__ = ["TuneConfig", "WorkerStats", "create_or_load", "join_study", "run_worker",
           "counted_trials", "is_infeasible_failure",
           "bound_threshold",
           "heartbeat_batch",
           "worker_seed", "MULTI_OBJECTIVES", "EVAL_ATTR", "WORKERS_ATTR", "MAX_SEED"]

#: Second objectives of the multi-objective mode.
MULTI_OBJECTIVES: tuple[str, ...] = ("effort", "chattering")
#: User attribute of a scored trial: per-plant scores, effort, chattering, violations.
EVAL_ATTR = "eval"
#: Study user attribute: how many workers have joined the study (the next one's number).
WORKERS_ATTR = "workers_joined"
_INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class TuneConfig:
    """Everything that defines a study (workers of one study must agree on it).

    Parameters
    ----------
    controller : {"pid", "smc", "smc_ndo"}
    n_trials : int
        Total trials of the study (over all workers and reruns), >= 1.
    sampler : str
        :data:`tuning.samplers.SAMPLERS` (or the multi-objective ones).
    multi_objective : {"effort", "chattering"} or None
    shared : bool
        One gain set for all axes.
    n_plants : int
        Training plants K (nominal + K-1 randomised).
    n_references : int
        Training curves, curve ``i`` in band ``i mod len(BANDS)``
        (:data:`tuning.objective.BANDS`; default two per band).
    n_validation : int
        Validation curves (re-scoring of the best trials; default three per band).
    n_validation_plants : int
        Validation plants (nominal + randomised ones that training never saw).
    top_k : int
        Best feasible training trials re-scored on validation.
    band_limit : float or None
        A re-scored trial is admissible only if, on every band of the
        validation set and every axis, its mean true-pose RMSE over the
        paper's is at most this (1.0: nowhere worse than the paper's gains);
        None: no such limit.
    seed : int
        Seed of the sets and of the samplers, in ``[0, 2**32 - 1]``: worker ``k``
        of the study (numbered by the storage) seeds its sampler with
        ``worker_seed(seed, k)``.
    batch : int
        Trials asked and evaluated per compiled call.
    pruner : {"bound", "none", "wilcoxon", "median"} or None
        None: ``bound`` with the TPE and random samplers (where it changes no
        proposal and no choice), ``none`` otherwise (:func:`run_worker`).
    cvar_alpha : float or None
        Aggregate plants by CVaR at this tail fraction instead of the mean.
    bounds : dict
        Gain range overrides ``{name: (low, high)}``.
    timeout : float or None
        Stop asking after this many seconds (per worker) [s].
    eval_processes : int
        Processes that evaluate each batch of a worker, and the choice, each on
        a share of the plants (the same numbers as one process; not with the
        chattering objective).
    plant : dict, optional
        The nominal plant as :meth:`ztt_env.StageParams.to_dict` gives it (``--plant``,
        e.g. a ``ztt identify`` twin): the training and validation plants are it and
        plants drawn around it; default (None) the paper's stage.
    """

    controller: str = "smc_ndo"
    n_trials: int = 1000
    sampler: str = "tpe"
    multi_objective: str | None = None
    shared: bool = False
    n_plants: int = 8
    n_references: int = 2 * len(BANDS)
    n_validation: int = 3 * len(BANDS)
    n_validation_plants: int = 64
    top_k: int = 50
    band_limit: float | None = 1.0
    seed: int = 0
    batch: int = 8
    pruner: str | None = None
    cvar_alpha: float | None = None
    bounds: dict = field(default_factory=dict)
    timeout: float | None = None
    eval_processes: int = 1
    plant: dict | None = None

    def __post_init__(self) -> None:
        for name, lo in (("n_trials", 1), ("n_plants", 1), ("n_references", 1),
                         ("n_validation", 1), ("n_validation_plants", 1), ("top_k", 1),
                         ("batch", 1), ("eval_processes", 1)):
            check_int(name, getattr(self, name), lo=lo)
        check_int("seed", self.seed, lo=0, hi=MAX_SEED)
        if self.cvar_alpha is not None:
            check_number("cvar_alpha", self.cvar_alpha, 0.0, 1.0, lo_open=True)
        if self.band_limit is not None:
            check_number("band_limit", self.band_limit, 0.0, lo_open=True)
        if self.multi_objective is not None and self.multi_objective not in MULTI_OBJECTIVES:
            raise ValueError(f"unknown multi-objective {self.multi_objective!r}; allowed: "
                             f"{', '.join(MULTI_OBJECTIVES)}")
        allowed = MULTI_OBJECTIVE_SAMPLERS if self.multi_objective else SAMPLERS
        if self.sampler not in allowed:
            mode = "multi-objective" if self.multi_objective else "single-objective"
            raise ValueError(f"unknown {mode} sampler {self.sampler!r}; allowed: "
                             f"{', '.join(allowed)}")
        if self.pruner is not None and self.pruner not in PRUNERS:
            raise ValueError(f"unknown pruner {self.pruner!r}; allowed: {', '.join(PRUNERS)}")
        if self.pruning == "bound" and self.sampler not in BOUND_SAMPLERS:
            raise ValueError(f"--pruner: 'bound' would hide stopped trials from the "
                             f"{self.sampler} sampler (it learns from complete trials only); "
                             f"use it with {' or '.join(BOUND_SAMPLERS)}, or --pruner none")
        if self.eval_processes > 1 and self.multi_objective == "chattering":
            raise ValueError("--eval-processes: the chattering objective runs in one process "
                             "(use --eval-processes 1)")
        if self.multi_objective and self.pruning != "none":
            raise ValueError(f"--pruner: {self.pruning!r} cannot prune a multi-objective study; "
                             "use --pruner none")
        if self.timeout is not None and not (self.timeout > 0):
            raise ValueError(f"timeout={self.timeout!r} must be > 0 s")
        self.space()  # validates controller and bounds
        make_pruner(self.pruning)
        self.nominal_plant()  # an invalid plant fails here, in one line

    @property
    def pruning(self) -> str:
        """The pruner the study uses: ``pruner``, or its default for the sampler."""
        if self.pruner is not None:
            return self.pruner
        return default_pruner(self.sampler, self.multi_objective is not None)

    def space(self) -> SearchSpace:
        """Return the search space."""
        return default_space(self.controller, self.shared, self.bounds)

    def identity(self) -> dict[str, Any]:
        """Return what every worker of one study must share (stored in the study)."""
        d = asdict(self)
        for k in ("n_trials", "timeout", "batch", "top_k", "n_validation",
                  "n_validation_plants", "band_limit", "eval_processes"):
            d.pop(k)
        d["bounds"] = {k: list(v) for k, v in sorted(self.bounds.items())}
        d["pruner"] = self.pruning
        if self.plant is None:  # the paper's stage, as every study before --plant
            d.pop("plant")
        return d

    def nominal_plant(self) -> StageParams:
        """Return the nominal plant: :attr:`plant`, or the paper's stage."""
        return StageParams() if self.plant is None else StageParams.from_dict(self.plant)

    def _plants(self, n: int, seed: int) -> list[StageParams] | None:
        """Return the plants of a set around :attr:`plant` (None: the sets draw their own)."""
        return None if self.plant is None else training_plants(n, seed,
                                                               nominal=self.nominal_plant())

    def training_set(self) -> ReferenceSet:
        """Build the seeded training set."""
        return reference_set("train", self.n_references, self.n_plants, self.seed,
                             plants=self._plants(self.n_plants, self.seed))

    def validation_set(self) -> ReferenceSet:
        """Build the seeded validation set (validation curves on plants of its own)."""
        pseed = validation_plant_seed(self.seed)
        return reference_set("validation", self.n_validation, self.n_validation_plants,
                             self.seed, plant_seed=pseed,
                             plants=self._plants(self.n_validation_plants, pseed))


@dataclass
class WorkerStats:
    """What one worker did.

    Attributes
    ----------
    worker : int or None
        The worker's number in the study (handed out by the storage).
    sampler_seed : int or None
        The seed its sampler drew from.
    told, pruned, infeasible, batches : int
        Trials told (all states), pruned, scored infeasible; batches evaluated.
    wall_s, eval_s : float
        Wall time of the worker and of its evaluation calls [s].
    interrupted : bool
        Stopped by Ctrl-C.
    """

    worker: int | None = None
    sampler_seed: int | None = None
    told: int = 0
    pruned: int = 0
    infeasible: int = 0
    batches: int = 0
    wall_s: float = 0.0
    eval_s: float = 0.0
    interrupted: bool = False


def _directions(cfg: TuneConfig) -> list[str]:
    return ["minimize", "minimize"] if cfg.multi_objective else ["minimize"]


def worker_seed(seed: int, worker: int) -> int:
    """Return the sampler seed of worker ``worker`` of a study seeded ``seed``.

    Worker 0 uses ``seed`` itself: a study run by one worker samples from the
    study seed. Worker ``k >= 1`` uses the first word of
    ``numpy.random.SeedSequence(seed, spawn_key=(k,))``, the ``k``-th child
    stream of the study seed: independent of every other worker's stream and
    of the streams of other study seeds, yet a function of ``(seed, k)``
    alone, so the trials a worker draws are reproducible.

    Parameters
    ----------
    seed : int
        Study seed, in ``[0, 2**32 - 1]``.
    worker : int
        Worker number in the study, ``>= 0``.

    Returns
    -------
    int
        In ``[0, 2**32 - 1]`` (what every Optuna sampler accepts).
    """
    seed = check_int("seed", seed, lo=0, hi=MAX_SEED)
    worker = check_int("worker", worker, lo=0)
    if worker == 0:
        return seed
    return int(np.random.SeedSequence(seed, spawn_key=(worker,)).generate_state(1)[0])


def _sampler(cfg: TuneConfig, seed: int) -> Any:
    space = cfg.space()
    return make_sampler(cfg.sampler, seed, multi_objective=cfg.multi_objective is not None,
                        x0=space.params_from_gains(space.paper_gains()),
                        popsize=cfg.batch if cfg.sampler in ("cmaes", "nsga2") else None)


def _create_or_load_locked(cfg: TuneConfig, handle: StorageHandle, study_name: str,
                           sampler: Any) -> Any:
    """Create or load the study with ``sampler`` (the caller holds the study's lock)."""
    import optuna

    space = cfg.space()
    study = optuna.create_study(storage=handle.storage, study_name=study_name,
                                directions=_directions(cfg), sampler=sampler,
                                pruner=make_pruner(cfg.pruning), load_if_exists=True)
    ident = cfg.identity()
    have = study.user_attrs.get("config")
    if have is None:
        study.set_user_attr("config", ident)
        study.set_user_attr("space", space.to_dict())
    elif have != ident:
        diff = sorted(k for k in set(have) | set(ident) if have.get(k) != ident.get(k))
        raise ValueError(f"study {study_name!r} in this storage was made with other "
                         f"options ({', '.join(f'{k}={have.get(k)!r}' for k in diff)}); "
                         "use the same options or another --study-name")
    if not study.get_trials(deepcopy=False):
        study.enqueue_trial(space.params_from_gains(space.paper_gains()),
                            user_attrs={"paper": True})
    return study


def create_or_load(cfg: TuneConfig, handle: StorageHandle, study_name: str) -> Any:
    """Create the study or load it; enqueue the paper's gains as trial 0 in a new one.

    The returned study is for reading and choosing; a worker that asks
    trials joins with :func:`join_study` instead (its own sampler stream).
    Its sampler is seeded like worker 0's.

    Raises
    ------
    ValueError
        If an existing study of that name was made with other options.
    """
    with handle.lock(study_name):
        return _create_or_load_locked(cfg, handle, study_name, _sampler(cfg, cfg.seed))


def join_study(cfg: TuneConfig, handle: StorageHandle, study_name: str,
               sampler_seed: int | None = None) -> tuple[Any, int, int]:
    """Create or load the study and join it as its next worker.

    Under the study's lock (the storage's: a file lock or a PostgreSQL
    advisory lock, so race-free across processes and machines) the worker
    reads the study's :data:`WORKERS_ATTR` count, takes it as its number
    ``k`` and stores ``k + 1``. Its sampler is seeded with
    ``worker_seed(cfg.seed, k)``: the workers of one study, started with the
    same command and seed, each draw their own points, and a rerun that
    resumes the study joins as a new worker (it does not redraw the trials
    of the first run).

    Parameters
    ----------
    cfg : TuneConfig
    handle : StorageHandle
    study_name : str
    sampler_seed : int, optional
        Seed the sampler with this instead of ``worker_seed(cfg.seed, k)``
        (a benchmark that varies the sampler's seed on one training set).

    Returns
    -------
    study : optuna.Study
        With this worker's sampler.
    worker : int
        Its number ``k`` in the study (0 for the first to join).
    sampler_seed : int

    Raises
    ------
    ValueError
        If an existing study of that name was made with other options.
    """
    import optuna

    with handle.lock(study_name):
        study = _create_or_load_locked(cfg, handle, study_name, _sampler(cfg, cfg.seed))
        worker = int(study.user_attrs.get(WORKERS_ATTR, 0))
        study.set_user_attr(WORKERS_ATTR, worker + 1)
    seed = worker_seed(cfg.seed, worker) if sampler_seed is None else int(sampler_seed)
    study = optuna.load_study(study_name=study_name, storage=handle.storage,
                              sampler=_sampler(cfg, seed), pruner=make_pruner(cfg.pruning))
    return study, worker, seed


def _counts(trials: Sequence[Any]) -> tuple[int, int]:
    """(trials that count towards the total, trials waiting to run)."""
    from optuna.trial import TrialState

    n, waiting = 0, 0
    for t in trials:
        if t.state == TrialState.WAITING:
            waiting += 1
            n += 1
        elif t.state in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING):
            n += 1
        elif t.state == TrialState.FAIL and is_infeasible_failure(t):
            n += 1
    return n, waiting


def is_infeasible_failure(trial: Any) -> bool:
    """Whether a FAIL trial was scored infeasible (it counts; a lost one does not)."""
    r = trial.user_attrs.get(REASON_ATTR)
    return isinstance(r, dict) and bool(r.get("infeasible"))


def counted_trials(study: Any) -> int:
    """Trials that count towards the requested total (finished, running or queued)."""
    return _counts(study.get_trials(deepcopy=False))[0]


def _tell(study: Any, trial: Any, out: Outcome, cfg: TuneConfig, stats: WorkerStats) -> None:
    import optuna

    # one constraint (the count of bad runs and samples) and one user attribute: every
    # storage write is a journal append, so a trial writes as few as it can
    trial.set_constraint(CONSTRAINT_NAME, float(sum(out.constraints)))
    trial.set_user_attr(EVAL_ATTR, {
        "per_plant": [float(x) for x in out.per_plant], "effort": out.effort,
        "chattering": out.chattering,
        "violations": dict(zip(VIOLATIONS, out.constraints, strict=True))})
    values: list[float] = [out.score]
    if cfg.multi_objective == "effort":
        values.append(out.effort)
    elif cfg.multi_objective == "chattering":
        values.append(float("nan") if out.chattering is None else out.chattering)
    finite = all(math.isfinite(v) for v in values)
    if not out.feasible:
        stats.infeasible += 1
    if not finite or (not out.feasible and not supports_constraints(cfg.sampler)):
        trial.set_user_attr(REASON_ATTR, {"infeasible": True,
                                          "why": out.reason or "non-finite score"})
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        return
    if not out.feasible:
        trial.set_user_attr(REASON_ATTR, {"infeasible": True, "why": out.reason})
    study.tell(trial, values)


def bound_threshold(trials: Sequence[Any], top_k: int) -> float | None:
    """Return the score a trial must provably exceed to be stopped by the ``bound`` pruner.

    The ``max(top_k, TPE_MAX_BELOW)``-th best score among the study's feasible
    complete trials (None while it has fewer). That value only falls as the
    study goes on, so a trial whose score exceeds it is never among the
    ``top_k`` re-scored on validation (it cannot be chosen), nor among the
    best trials TPE models (at most :data:`~tuning.samplers.TPE_MAX_BELOW`,
    all feasible and complete once that many exist); TPE then treats it as
    one of "the rest", complete or pruned, so its proposals and the choice
    are those of the same study without pruning.

    Parameters
    ----------
    trials : sequence of FrozenTrial
    top_k : int

    Returns
    -------
    float or None
    """
    from optuna.trial import TrialState

    k = max(int(top_k), TPE_MAX_BELOW)
    vals = sorted(t.values[0] for t in trials
                  if t.state == TrialState.COMPLETE and t.values and is_feasible(t))
    return float(vals[k - 1]) if len(vals) >= k else None


def _tell_stopped(study: Any, trial: Any, st: Stopped, threshold: float,
                  stats: WorkerStats) -> None:
    import optuna

    trial.set_constraint(CONSTRAINT_NAME, float(sum(st.constraints)))
    trial.set_user_attr(EVAL_ATTR, {
        "stopped": st.why, "lower_bound": st.lower_bound, "threshold": threshold,
        "runs": st.runs, "violations": dict(zip(VIOLATIONS, st.constraints, strict=True))})
    study.tell(trial, state=optuna.trial.TrialState.PRUNED)
    stats.pruned += 1


def _evaluate_batch(study: Any, trials: list[Any], objective: Objective, cfg: TuneConfig,
                    stats: WorkerStats, plant_order: np.ndarray,
                    beat: Callable[[list[Any]], None] | None = None,
                    threshold: float | None = None) -> None:
    import optuna

    params = [t.params for t in trials]
    if cfg.pruning == "none" or (cfg.pruning == "bound" and threshold is None):
        for t, out in zip(trials, objective(params), strict=True):
            _tell(study, t, out, cfg, stats)
        return
    if cfg.pruning == "bound":
        assert threshold is not None

        def between(alive: list[int]) -> None:
            if beat is not None:
                beat([trials[i] for i in alive])

        for t, o in zip(trials, objective.bounded(params, threshold, stop_infeasible=True,
                                                  between=between), strict=True):
            if isinstance(o, Stopped):
                _tell_stopped(study, t, o, threshold, stats)
            else:
                _tell(study, t, o, cfg, stats)
        return
    alive = list(range(len(trials)))
    per_plant = np.zeros((len(trials), objective.n_plants))
    evs: list[list[Any]] = [[None] * objective.n_plants for _ in trials]
    for step, j in enumerate(plant_order):
        scores, ev = objective.per_plant_scores([params[i] for i in alive], int(j))
        still = []
        for k, i in enumerate(alive):
            per_plant[i, j] = scores[k, 0]
            evs[i][j] = (ev, k)
            trials[i].report(float(scores[k, 0]), step)
            if trials[i].should_prune():
                trials[i].set_user_attr("pruned_after_plants", step + 1)
                study.tell(trials[i], state=optuna.trial.TrialState.PRUNED)
                stats.pruned += 1
            else:
                still.append(i)
        alive = still
        if not alive:
            return
        if beat is not None:  # between compiled calls (they hold the GIL)
            beat([trials[i] for i in alive])
    for i in alive:
        merged = _merge_plants([evs[i][j] for j in range(objective.n_plants)])
        out = objective.outcomes(per_plant[i:i + 1], merged)[0]
        _tell(study, trials[i], out, cfg, stats)


def _merge_plants(parts: Sequence[tuple[Any, int]]) -> Any:
    """One gain set's Evaluation over all plants from per-plant evaluations."""

    def cat(name: str) -> Any:
        arrs = [getattr(ev, name) for ev, _ in parts]
        if arrs[0] is None:
            return None
        return np.concatenate([a[k:k + 1] for a, (_, k) in zip(arrs, parts, strict=True)],
                              axis=2)

    return Evaluation(cat("rmse_true"), cat("rmse_measured"), cat("effort_rms"),
                      cat("chattering"), cat("saturation_count"), cat("probe_out_count"),
                      cat("diverged"))


def heartbeat_batch(batch: int, per_trial_s: float | None) -> int:
    """Trials per batch on a heartbeat storage: each compiled call under ``MAX_CALL_S``.

    The kernels hold the GIL, so the heartbeat thread is silent during a
    call; the batch is sized from the measured time of one trial so that a
    call stays under a third of the grace period. The first batch (nothing
    measured yet) is one trial.

    Parameters
    ----------
    batch : int
        Requested trials per batch (``--batch``).
    per_trial_s : float or None
        Measured evaluation time of one trial [s].

    Returns
    -------
    int
        In ``[1, batch]``.
    """
    if per_trial_s is None:
        return 1
    if per_trial_s <= 0:
        return batch
    return max(1, min(batch, int(MAX_CALL_S / per_trial_s)))


def _ask(study: Any, handle: StorageHandle, study_name: str, cfg: TuneConfig, dists: dict,
         me: dict, per_trial_s: float | None, asked: list[Any]) -> float | None:
    """Ask the next batch under the storage lock into ``asked``; return the bound's threshold.

    Never more than the study's remaining total (the trials waiting count); with a
    heartbeat, no more than one compiled call can carry (:func:`heartbeat_batch`).
    """
    with handle.lock(study_name):
        handle.fail_stale(study)
        trials = study.get_trials(deepcopy=False)
        n, waiting = _counts(trials)
        threshold = bound_threshold(trials, cfg.top_k) if cfg.pruning == "bound" else None
        n_ask = min(cfg.batch, waiting + max(0, cfg.n_trials - n))
        if handle.has_heartbeat:
            n_ask = min(n_ask, heartbeat_batch(cfg.batch, per_trial_s))
        for _ in range(n_ask):
            t = study.ask(dists)
            t.set_user_attr(WORKER_ATTR, me)
            asked.append(t)
    return threshold


def run_worker(cfg: TuneConfig, handle: StorageHandle, study_name: str, *,
               objective: Objective | None = None,
               on_batch: Callable[[Any, WorkerStats], None] | None = None,
               sampler_seed: int | None = None) -> WorkerStats:
    """Join the study and run batches of trials until it holds ``cfg.n_trials`` (or the timeout).

    The worker takes the study's next worker number ``k`` from the storage
    (:func:`join_study`) and samples from ``worker_seed(cfg.seed, k)``; every
    trial it asks records ``{"host", "pid", "index": k, "sampler_seed"}`` in
    its :data:`~tuning.storage.WORKER_ATTR` user attribute.

    Parameters
    ----------
    cfg : TuneConfig
    handle : StorageHandle
    study_name : str
    objective : Objective, optional
        A prepared objective (else built from ``cfg``).
    on_batch : callable, optional
        Called ``(study, stats)`` after every batch (progress).
    sampler_seed : int, optional
        Seed the sampler with this instead (see :func:`join_study`).

    Returns
    -------
    WorkerStats
        On Ctrl-C the running batch is failed (marked interrupted, not
        counted, so a rerun redoes it) and ``interrupted`` is set.
    """
    import optuna

    t0 = time.perf_counter()
    if sampler_seed is not None:
        check_int("sampler_seed", sampler_seed, lo=0, hi=MAX_SEED)
    study, worker, seed = join_study(cfg, handle, study_name, sampler_seed)
    stats = WorkerStats(worker=worker, sampler_seed=seed)
    obj = objective if objective is not None else Objective(
        cfg.space(), cfg.training_set(), cfg.cvar_alpha,
        chattering=cfg.multi_objective == "chattering", processes=cfg.eval_processes)
    dists = cfg.space().distributions()
    plant_order = np.random.default_rng(cfg.seed).permutation(obj.n_plants)
    me = {"host": socket.gethostname(), "pid": os.getpid(), "index": worker,
          "sampler_seed": seed}
    per_trial_s: float | None = None  # measured evaluation time of one trial [s]
    warned = False
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    while True:
        if cfg.timeout is not None and time.perf_counter() - t0 > cfg.timeout:
            break
        asked: list[Any] = []
        try:
            threshold = _ask(study, handle, study_name, cfg, dists, me, per_trial_s, asked)
            if not asked:
                break
            te = time.perf_counter()
            ids: dict[int, int] = {}
            if handle.has_heartbeat:  # the heartbeat addresses trials by storage id
                ids = dict(zip([t.number for t in asked],
                               handle.trial_ids(study, [t.number for t in asked]), strict=True))

            def beat(alive: list[Any], ids: dict[int, int] = ids) -> None:
                handle.beat([ids[t.number] for t in alive if t.number in ids])

            with handle.heartbeat(list(ids.values())):
                _evaluate_batch(study, asked, obj, cfg, stats, plant_order, beat, threshold)
            took = time.perf_counter() - te
            stats.eval_s += took
            per_trial_s = took / len(asked)
            if handle.has_heartbeat and per_trial_s > MAX_CALL_S and not warned:
                warned = True
                warnings.warn(f"one trial takes {per_trial_s:.1f} s in one compiled call, "
                              f"more than {MAX_CALL_S:.0f} s: the heartbeat cannot beat "
                              "during it (the kernels hold the GIL) and other workers may "
                              "re-queue live trials; use fewer --references/--plants or "
                              "--pruner (one call per plant)", RuntimeWarning, stacklevel=2)
            stats.told += len(asked)
            stats.batches += 1
        except KeyboardInterrupt:
            stats.interrupted = True
            for t in asked:
                try:
                    t.set_user_attr(REASON_ATTR, {"infeasible": False, "why": _INTERRUPTED})
                    study.tell(t, state=optuna.trial.TrialState.FAIL)
                except Exception:  # noqa: BLE001 - already told, or storage gone
                    pass
            break
        if on_batch is not None:
            on_batch(study, stats)
    if objective is None:
        obj.close()
    stats.wall_s = time.perf_counter() - t0
    return stats
