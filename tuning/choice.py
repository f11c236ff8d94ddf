"""The choice of a tuning study: the best few trials re-scored on validation curves.

:func:`choose` re-scores the best few feasible trials (the Pareto front in
multi-objective mode) on *validation* references and picks the best there
(docs/model.md §7): the training score never chooses.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tuning.objective import (
    Objective,
    Outcome,
    ReferenceSet,
    Stopped,
)
from tuning.samplers import (
    is_feasible,
)
from tuning.study import TuneConfig
from ztt_env.paper import AXES

__all__ = ["Choice", "choose", "feasible_complete", "PROGRESS_S"]

#: Most seconds between two progress lines of :func:`choose`.
PROGRESS_S = 5.0


@dataclass
class Choice:
    """The chosen gains and the evidence for them.

    Attributes
    ----------
    trial_number : int
    params : dict
        Optuna parameters of the chosen trial.
    gains : dict
        Gains as ``gains.json`` stores them.
    train_score, validation_score : float
    paper_validation_score : float
        The paper's gains on the validation set (1.0 by construction).
    candidates : list of dict
        Every re-scored trial: number, training and validation score,
        feasibility on validation.
    pareto : list of dict
        Multi-objective: the feasible Pareto front (number, values).
    """

    trial_number: int
    params: dict
    gains: dict
    train_score: float
    validation_score: float
    paper_validation_score: float
    candidates: list = field(default_factory=list)
    pareto: list = field(default_factory=list)


def feasible_complete(study: Any) -> list[Any]:
    """Return the study's complete trials that are feasible (no constraint violated)."""
    from optuna.trial import TrialState  # the tune extra

    out = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        if is_feasible(t):
            out.append(t)
    return out


def _pareto(trials: Sequence[Any]) -> list[Any]:
    vals = np.array([t.values for t in trials])
    keep = []
    for i, v in enumerate(vals):
        dominated = np.any(np.all(vals <= v, axis=1) & np.any(vals < v, axis=1))
        if not dominated:
            keep.append(trials[i])
    return keep


def _candidate_row(t: Any, o: Outcome | Stopped, names: list[str],
                   band_limit: float | None) -> dict[str, Any]:
    """One re-scored candidate of :func:`choose` (a full outcome, or a provable stop)."""
    row: dict[str, Any] = {"number": t.number, "train_score": float(t.values[0]),
                           "paper": bool(t.user_attrs.get("paper"))}
    if isinstance(o, Stopped):
        b, ax = np.unravel_index(int(np.nanargmax(o.band_axis_lower_bound)),
                                 o.band_axis_lower_bound.shape)
        worst = float(o.band_axis_lower_bound[b, ax])
        why = {"bound": f"stopped after {o.runs} runs: its validation score is at least "
                        f"{o.lower_bound:.4f}, above the best admissible one",
               "infeasible": f"infeasible on validation (stopped after {o.runs} runs)",
               "band": f"stopped after {o.runs} runs: its mean ratio on {names[b]} "
                       f"{AXES[ax]} is at least {worst:.3f}, above --band-limit"}[o.why]
        return {**row, "validation_score": None, "validation_lower_bound": o.lower_bound,
                "stopped": o.why, "validation_feasible": False if o.why == "infeasible" else None,
                "validation_reason": why, "worst_band_axis_lower_bound": worst,
                "worst_band_axis_at": f"{names[b]} {AXES[ax]}",
                "within_band_limit": (True if band_limit is None else
                                      False if o.why == "band" else None)}
    ba = o.band_axis if o.band_axis is not None else np.full((1, 3), np.nan)
    b, ax = np.unravel_index(int(np.nanargmax(ba)), ba.shape)
    worst = float(ba[b, ax])
    return {**row, "validation_score": o.score, "validation_feasible": o.feasible,
            "validation_reason": o.reason, "worst_band_axis": worst,
            "worst_band_axis_at": f"{names[b]} {AXES[ax]}",
            "within_band_limit": bool(band_limit is None or worst <= band_limit)}


def choose(cfg: TuneConfig, study: Any, validation: ReferenceSet | None = None, *,
           upto: int | None = None, objective: Objective | None = None,
           progress: Callable[[str], None] | None = None) -> Choice:
    """Re-score the best feasible trials on validation curves; return the best there.

    Single objective: the ``top_k`` best training scores (and the paper's
    trial). Multi-objective: the feasible Pareto front (and the paper's).
    A candidate infeasible on validation cannot be chosen, nor one whose mean
    ratio to the paper's on some band and axis of the validation set exceeds
    ``cfg.band_limit`` (the paper's trial, 1.0 everywhere, always passes a
    limit of at least 1).

    The candidates are re-scored one by one in the order of their training
    scores, band by band (:meth:`Objective.bounded`, the fast50 curves first),
    and a candidate stops as soon as it provably cannot be chosen: a run
    evaluated is infeasible, a lower bound of one band's mean ratio exceeds
    the band limit, or a lower bound of its validation score exceeds the best
    admissible score so far. The choice is the one a full re-scoring of every
    candidate makes. The best training trial is always scored in full; the
    paper's trial is the baseline itself (:meth:`Objective.paper_outcome`).

    Parameters
    ----------
    cfg : TuneConfig
    study : optuna.Study
    validation : ReferenceSet, optional
        Default ``cfg.validation_set()``.
    upto : int, optional
        Consider only trials numbered below this (the choice after ``upto`` trials).
    objective : Objective, optional
        A prepared validation objective (saves its baseline runs).
    progress : callable, optional
        Receives a line when the paper's validation runs are done, then after a
        candidate at most every :data:`PROGRESS_S` seconds and after the last one (so
        a long choice is never silent).

    Raises
    ------
    ValueError
        If the study has no feasible complete trial.
    """
    feas = [t for t in feasible_complete(study) if upto is None or t.number < upto]
    if not feas:
        raise ValueError(f"study {study.study_name!r} has no feasible complete trial to "
                         "choose from")
    space = cfg.space()
    paper_trials = [t for t in feas if t.user_attrs.get("paper")]
    pareto: list[Any] = []
    if cfg.multi_objective:
        pareto = sorted(_pareto(feas), key=lambda t: t.values[0])
        cands = list(pareto)
    else:
        cands = sorted(feas, key=lambda t: t.value)[:cfg.top_k]
    for p in paper_trials[:1]:
        if p not in cands:
            cands.append(p)
    if objective is not None:
        vobj = objective
    else:
        vobj = Objective(space, cfg.validation_set() if validation is None else validation,
                         cfg.cvar_alpha, processes=cfg.eval_processes)
    paper_out = vobj.paper_outcome()
    rows = _rescore(cfg, vobj, cands, paper_out, progress or (lambda _line: None))
    if objective is None:
        vobj.close()
    ok = [(r, t) for r, t in zip(rows, cands, strict=True)
          if r["validation_score"] is not None and r["validation_feasible"]
          and r["within_band_limit"]]
    if not ok:
        raise ValueError("no re-scored trial is feasible on the validation set"
                         + ("" if cfg.band_limit is None else
                            f" and within --band-limit {cfg.band_limit:g}"))
    best_row, chosen = min(ok, key=lambda rt: rt[0]["validation_score"])
    return Choice(chosen.number, dict(chosen.params), space.gains_from_params(chosen.params),
                  float(chosen.values[0]), float(best_row["validation_score"]),
                  float(paper_out.score), rows,
                  [{"number": t.number, "values": [float(v) for v in t.values]}
                   for t in pareto])


def _rescore(cfg: TuneConfig, vobj: Objective, cands: list[Any], paper_out: Outcome,
             say: Callable[[str], None]) -> list[dict[str, Any]]:
    """Re-score the candidates in order on validation (see :func:`choose`); their rows."""
    names = vobj.refset.band_names()
    rows: list[dict[str, Any]] = []
    best: float | None = None  # best admissible validation score so far
    t0 = last = time.perf_counter()
    say(f"  the paper's gains on the validation runs: done ({len(cands)} candidates next)")
    for k, t in enumerate(cands):
        if t.user_attrs.get("paper"):
            o: Outcome | Stopped = paper_out
        elif k == 0:  # the best training trial: in full, for the record
            o = vobj([t.params])[0]
        else:
            o = vobj.bounded([t.params], best, stop_infeasible=True,
                             band_limit=cfg.band_limit)[0]
        row = _candidate_row(t, o, names, cfg.band_limit)
        rows.append(row)
        if row["validation_score"] is not None and row["validation_feasible"] and row[
                "within_band_limit"]:
            best = row["validation_score"] if best is None else min(best,
                                                                    row["validation_score"])
        now = time.perf_counter()
        if now - last >= PROGRESS_S or k == len(cands) - 1:
            last = now
            say(f"  candidate {k + 1}/{len(cands)} re-scored; best admissible validation "
                f"so far {'none' if best is None else f'{best:.4f}'} ({now - t0:.0f} s)")
    return rows
