"""Optuna samplers and pruners by name, seeded.

``tpe``: multivariate TPE with the constant liar (several workers and a batch
of asked trials do not pile onto one point); ``gp``: Optuna's GPSampler;
``cmaes``: CMA-ES (the ``cmaes`` package) started at the paper's gains;
``random``; ``nsga2``: NSGA-II (multi-objective). In multi-objective mode the
allowed samplers are ``nsga2``, ``gp``, ``tpe`` and ``random``.

Constraints: a study sets each trial's constraint values with
``Trial.set_constraint`` (:data:`CONSTRAINT_NAME`; feasible iff <= 0),
which TPE, GP and NSGA-II model; CMA-ES does not support constraints, so its
study records infeasible trials as failed (with the reason) instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["SAMPLERS", "MULTI_OBJECTIVE_SAMPLERS", "PRUNERS", "BOUND_SAMPLERS", "TPE_MAX_BELOW",
           "default_pruner", "make_sampler", "make_pruner",
           "supports_constraints", "is_feasible", "CONSTRAINT_NAME", "VIOLATIONS"]

#: Single-objective sampler names.
SAMPLERS: tuple[str, ...] = ("tpe", "gp", "cmaes", "random")
#: Multi-objective sampler names.
MULTI_OBJECTIVE_SAMPLERS: tuple[str, ...] = ("nsga2", "gp", "tpe", "random")
#: Pruner names: ``bound`` (exact: stops a trial whose score provably cannot reach the
#: study's best ones, :func:`tuning.study.run_worker`), ``none``, and Optuna's
#: ``wilcoxon`` and ``median`` over plants.
PRUNERS: tuple[str, ...] = ("bound", "none", "wilcoxon", "median")
#: Samplers whose proposals ``bound`` pruning leaves unchanged: TPE splits the trials
#: into its best ones and the rest, and a stopped trial is never among its best
#: (random sampling reads no score at all). GP and CMA-ES learn only from complete
#: trials, so stopping one would hide what it showed them.
BOUND_SAMPLERS: tuple[str, ...] = ("tpe", "random")
#: TPE's largest number of "below" (best) trials: Optuna's default gamma,
#: ``min(ceil(0.1 n), 25)`` (tests/test_optuna_contract.py checks it).
TPE_MAX_BELOW = 25
#: The constraint of a trial: diverged runs + saturated samples + probe-out samples
#: (feasible iff 0); the three counts are kept apart in the trial's user attributes.
CONSTRAINT_NAME = "violations"
#: Names of the three counts.
VIOLATIONS: tuple[str, ...] = ("diverged_runs", "saturated_samples", "probe_out_samples")


def is_feasible(trial: Any) -> bool:
    """Whether a frozen trial's recorded constraints are all <= 0 (none recorded: True)."""
    return all(v <= 0.0 for v in trial.constraints.values())


def supports_constraints(name: str) -> bool:
    """Whether a study with sampler ``name`` records infeasible trials as complete.

    True for every sampler but CMA-ES: TPE, GP and NSGA-II model the
    constraints; random sampling ignores them (nothing to model) but the
    record is the same. CMA-ES cannot, so its infeasible trials fail.
    """
    return name != "cmaes"


def make_sampler(name: str, seed: int, *, multi_objective: bool = False,
                 x0: Mapping[str, float] | None = None, popsize: int | None = None) -> Any:
    """Build a seeded Optuna sampler by name.

    Parameters
    ----------
    name : str
        One of :data:`SAMPLERS` (or :data:`MULTI_OBJECTIVE_SAMPLERS`).
    seed : int
        Sampler seed (give each worker its own).
    multi_objective : bool
        The study has two objectives.
    x0 : mapping, optional
        CMA-ES start (the paper's gains).
    popsize : int, optional
        CMA-ES population (one generation is one batch).

    Raises
    ------
    ValueError
        On an unknown name or one that does not fit the mode.
    """
    import optuna  # the tune extra: this module's names are read without it (ztt --help)

    allowed = MULTI_OBJECTIVE_SAMPLERS if multi_objective else SAMPLERS
    if name not in allowed:
        mode = "multi-objective" if multi_objective else "single-objective"
        raise ValueError(f"unknown {mode} sampler {name!r}; allowed: {', '.join(allowed)}")
    s = int(seed)
    if name == "tpe":
        return optuna.samplers.TPESampler(multivariate=True, constant_liar=True, seed=s,
                                          n_startup_trials=10)
    if name == "gp":
        return optuna.samplers.GPSampler(seed=s)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(x0=dict(x0) if x0 else None, seed=s,
                                            popsize=popsize)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=s, population_size=popsize or 50)
    return optuna.samplers.RandomSampler(seed=s)


def default_pruner(sampler: str, multi_objective: bool) -> str:
    """Return the pruner a study uses unless told: ``bound`` where it is exact, else ``none``."""
    return "bound" if sampler in BOUND_SAMPLERS and not multi_objective else "none"


def make_pruner(name: str, n_startup_steps: int = 2) -> Any:
    """Build Optuna's pruner by name: ``wilcoxon`` (over plants), ``median``, else none.

    ``bound`` and ``none`` get Optuna's ``NopPruner``: the bound is applied by
    the worker itself (it needs the study's best scores, not one trial's).

    Raises
    ------
    ValueError
        On an unknown name.
    """
    import optuna  # the tune extra, as in make_sampler

    if name not in PRUNERS:
        raise ValueError(f"unknown pruner {name!r}; allowed: {', '.join(PRUNERS)}")
    if name == "wilcoxon":
        return optuna.pruners.WilcoxonPruner(p_threshold=0.1, n_startup_steps=n_startup_steps)
    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=n_startup_steps)
    return optuna.pruners.NopPruner()
