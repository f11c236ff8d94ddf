"""The robust tuning objective: the docs/model.md §7 score over random references × plants.

A :class:`ReferenceSet` is a seeded set of ``random`` references of one split
(train or validation) in speed bands (:data:`BANDS`), run on K plants (the
nominal one and K-1 domain-randomised training plants), each (reference,
plant) with its own sensor-noise seed. The :class:`Objective` holds the
paper's SMC-NDO on that set (the score's denominator, run once) and scores
many gain sets in one batched compiled call.

A gain set that diverges, saturates an amplifier or drives a probe out of its
range on any run is infeasible: the outcome carries the constraint values and
the reason, and the study records it as such (never as a plain score).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from baselines import make_controller
from baselines.evaluate import Evaluation, Evaluator, aggregate, paper_baseline
from tuning.pool import PlantPool, plant_shares
from tuning.space import SearchSpace
from ztt_env.params import StageParams
from ztt_env.protocol import (
    SPEED_BANDS,
    Band,
    band_references,
    reference_seeds,
    training_plants,
)
from ztt_env.references import Reference
from ztt_env.score import run_ratios
from ztt_env.validation import check_int, check_number

__all__ = ["Band", "BANDS", "ReferenceSet", "reference_set", "validation_plant_seed",
           "Outcome", "Stopped", "Objective", "BOUND_MARGIN",
           "DEFAULT_DURATION", "DEFAULT_LEAD_IN", "DEFAULT_DWELL", "DIVERGED_RATIO"]

#: Path proper of each training/validation curve [s].
DEFAULT_DURATION = 1.0
#: Lead-in and dwell of each curve [s] (shorter than the references' 0.5 / 0.2 s
#: defaults: the tuner's cost is proportional to the samples run).
DEFAULT_LEAD_IN = 0.3
DEFAULT_DWELL = 0.1


#: Ratio to the paper's RMSE that a diverged run (RMSE ``inf``) enters the score
#: with: finite, so that a sampler still learns the region is bad, and above any
#: run that stayed in the guard (the trial is infeasible in any case).
DIVERGED_RATIO = 1e3

#: Relative margin of every bound test: a lower bound must exceed its threshold by
#: more than this to stop a gain set. Far above the rounding of a mean of a few
#: thousand ratios (about 1e-13), so a bound computed in another order of summation
#: than the score never stops a gain set whose score equals the threshold.
BOUND_MARGIN = 1e-9

#: Speed bands of the training and validation curves (:data:`ztt_env.protocol.SPEED_BANDS`;
#: docs/tuning.md gives the reasoning from the test shapes' definitions).
BANDS: tuple[Band, ...] = SPEED_BANDS

#: Order of the bands in :meth:`Objective.stages` (any order is exact): first
#: fast50, where the gain sets of a study are furthest from the paper's and where
#: the band limit excludes most candidates on validation, then the other bands by
#: their typical ratio to the paper's, largest first, so that the lower bound of a
#: poor gain set's score rises fastest (docs/reports/tuning.md).
STAGE_BAND_ORDER: tuple[str, ...] = ("fast50", "very_slow", "slow", "fast20", "medium",
                                     "fast")


@dataclass(frozen=True)
class ReferenceSet:
    """References × plants × noise seeds a gain set is scored on.

    Attributes
    ----------
    split : {"train", "validation"}
    references : list of Reference, length n_refs (all of one length)
    plants : list of StageParams, length n_plants
    noise_seeds : numpy.ndarray of int64, shape (n_refs, n_plants)
    info : dict
        JSON-serialisable record (reference seeds, bands, plant seed, ...).
    """

    split: str
    references: list[Reference]
    plants: list[StageParams]
    noise_seeds: np.ndarray
    info: dict = field(default_factory=dict)

    def band_names(self) -> list[str]:
        """Names of the bands the curves are drawn in (one group if the set has none)."""
        bands = self.info.get("bands") or [{"name": "all"}]
        return [str(b.get("name") or f"band {i}") for i, b in enumerate(bands)]

    def band_of_curve(self) -> np.ndarray:
        """Band index of each curve (curve ``i`` in band ``i mod n_bands``), shape (n_refs,)."""
        return np.arange(len(self.references)) % len(self.band_names())


def reference_set(split: str, n_references: int, n_plants: int, seed: int = 0, *,
                  duration: float = DEFAULT_DURATION, bands: Sequence[Band] = BANDS,
                  lead_in: float = DEFAULT_LEAD_IN, dwell: float = DEFAULT_DWELL,
                  plant_seed: int | None = None,
                  plants: Sequence[StageParams] | None = None) -> ReferenceSet:
    """Build a seeded set of ``random`` curves of ``split`` on the training plants.

    Curve ``i`` is drawn in band ``i mod len(bands)``; its reference seed comes
    from :func:`ztt_env.protocol.reference_seeds` (split, n, seed), the plants
    from :func:`ztt_env.protocol.training_plants` (n_plants, plant_seed): the
    nominal plant and randomised ones from the training distribution (never a
    test plant).

    Parameters
    ----------
    split : {"train", "validation"}
    n_references : int
        Number of curves, >= 1.
    n_plants : int
        Number of plants (the nominal one first), >= 1.
    seed : int
        Seed of the reference draw and of the noise seeds.
    duration : float
        Path proper of each curve [s].
    bands : sequence of Band
    lead_in, dwell : float
        Lead-in and dwell of each curve [s].
    plant_seed : int, optional
        Seed of the plant draw (default ``seed``; the validation set of a
        study uses :func:`validation_plant_seed` so that it has plants of its
        own).
    plants : sequence of StageParams, optional
        Use these plants instead of drawing training plants.

    Returns
    -------
    ReferenceSet
    """
    check_int("n_references", n_references, lo=1)
    if plants is None:
        check_int("n_plants", n_plants, lo=1)
    check_int("seed", seed, lo=0)
    if not bands:
        raise ValueError("bands must not be empty")
    seeds = reference_seeds(split, int(n_references), seed)
    refs = band_references(split, seeds, duration=duration, bands=bands, lead_in=lead_in,
                           dwell=dwell)
    pseed = int(seed) if plant_seed is None else int(plant_seed)
    plist = list(plants) if plants is not None else training_plants(int(n_plants), pseed)
    base = 1_000_003 * (1 + int(seed)) + (0 if split == "train" else 500_000)
    noise = base + np.arange(len(refs) * len(plist), dtype=np.int64).reshape(len(refs),
                                                                             len(plist))
    info = {"split": split, "reference_seeds": seeds.tolist(), "n_plants": len(plist),
            "plant_seed": pseed if plants is None else None, "duration_s": float(duration),
            "lead_in_s": lead_in, "dwell_s": dwell, "bands": [b.__dict__ for b in bands],
            "noise_seed_base": int(base)}
    return ReferenceSet(split, refs, plist, noise, info)


def validation_plant_seed(seed: int) -> int:
    """Plant seed of a study's validation set: other randomised plants than training's.

    Both come from :func:`ztt_env.protocol.training_plants` (the training
    distribution, never a test plant), drawn with different seeds, so the
    choice of the best trial sees plants the sampler never scored.
    """
    return 1_000_000 + int(seed)


@dataclass(frozen=True)
class Outcome:
    """Result of one gain set on a reference set.

    Attributes
    ----------
    score : float
        Aggregated §7 score (mean or CVaR over plants); lower is better.
    per_plant : numpy.ndarray, shape (n_plants,)
        Score per plant (mean over references and axes).
    feasible : bool
    reason : str or None
        Why not feasible.
    constraints : list of float
        ``[diverged runs, saturated samples, probe-out samples]`` (feasible iff all 0).
    effort : float
        RMS effort over the paper's, averaged over runs and axes.
    chattering : float or None
        RMS effort change over the paper's, averaged over runs and axes.
    band_axis : numpy.ndarray or None, shape (n_bands, 3)
        Per band of the set (:meth:`ReferenceSet.band_names`) and axis, the
        mean over the band's curves and the plants of the true-pose RMSE over
        the paper's (capped at :data:`DIVERGED_RATIO`; NaN for a band without
        curves in the set).
    """

    score: float
    per_plant: np.ndarray
    feasible: bool
    reason: str | None
    constraints: list[float]
    effort: float
    chattering: float | None
    band_axis: np.ndarray | None = None


@dataclass(frozen=True)
class Stopped:
    """A gain set whose evaluation stopped early: it provably cannot reach a threshold.

    Every run's ratio to the paper's RMSE is >= 0, so the score of the runs
    evaluated so far, with the other runs counted as 0, is a lower bound of
    the full score (the mean and the CVaR both grow with every run's ratio).

    Attributes
    ----------
    lower_bound : float
        That lower bound of the score.
    stages : int
        Stages evaluated (of :meth:`Objective.stages`).
    runs : int
        (Curve, plant) runs evaluated.
    constraints : list of float
        ``[diverged runs, saturated samples, probe-out samples]`` on those runs.
    why : str
        ``"bound"`` (the lower bound exceeds the threshold), ``"infeasible"``
        (a run evaluated violates a constraint) or ``"band"`` (a band's mean
        ratio on one axis provably exceeds the band limit).
    band_axis_lower_bound : numpy.ndarray, shape (n_bands, 3)
        Lower bounds of the mean ratio per band and axis (as
        :attr:`Outcome.band_axis`), from the runs evaluated.
    """

    lower_bound: float
    stages: int
    runs: int
    constraints: list[float]
    why: str
    band_axis_lower_bound: np.ndarray


class Objective:
    """Score gain sets of one search space on a reference set, many at a time.

    Parameters
    ----------
    space : SearchSpace
    refset : ReferenceSet
    cvar_alpha : float, optional
        Aggregate over plants as the mean of the worst ``alpha`` fraction
        (CVaR); default the mean.
    chattering : bool
        Also measure the chattering (records the effort; slower).
    processes : int
        Processes that run each batch, each on a share of the plants
        (:class:`tuning.pool.PlantPool`; the same numbers as one process).
        With more than one, every evaluation runs stage by stage
        (:meth:`bounded`); not with ``chattering``.
    """

    def __init__(self, space: SearchSpace, refset: ReferenceSet,
                 cvar_alpha: float | None = None, chattering: bool = False,
                 processes: int = 1) -> None:
        if cvar_alpha is not None:
            check_number("cvar_alpha", cvar_alpha, 0.0, 1.0, lo_open=True)
        self.processes = check_int("processes", processes, lo=1)
        if self.processes > 1 and chattering:
            raise ValueError("processes > 1 needs chattering=False (the chattering is summed "
                             "chunk by chunk, in an order that depends on the batch)")
        self.space = space
        self.refset = refset
        self.cvar_alpha = cvar_alpha
        self.chattering = bool(chattering)
        self.baseline: Evaluation = paper_baseline(refset.references, refset.plants,
                                                   refset.noise_seeds, chattering=chattering)
        if self.baseline.diverged.any() or not np.all(self.baseline.rmse_true > 0):
            raise ValueError(f"the paper's SMC-NDO diverged on the {refset.split} set; it "
                             "cannot normalise the score")
        self._all = Evaluator(refset.references, refset.plants, refset.noise_seeds,
                              chattering=chattering)
        self._one: dict[int, Evaluator] = {}
        self._stage_eval: dict[int, Evaluator] = {}
        self._stages: list[tuple[np.ndarray, np.ndarray]] | None = None
        self._pool: Any = None

    @property
    def n_plants(self) -> int:
        """Number of plants of the set."""
        return len(self.refset.plants)

    def controllers(self, params_list: Sequence[Mapping[str, float]]) -> list[Any]:
        """Build one controller per parameter dict."""
        dt = self.refset.plants[0].dt
        return [make_controller(self.space.controller, self.space.gains_from_params(p), dt=dt)
                for p in params_list]

    def per_plant_scores(self, params_list: Sequence[Mapping[str, float]],
                         plant_index: int | None = None) -> tuple[np.ndarray, Evaluation]:
        """Per-plant scores of each gain set, on all plants or one.

        Returns
        -------
        scores : numpy.ndarray, shape (n_gains, n_plants) or (n_gains, 1)
        evaluation : Evaluation
        """
        rs = self.refset
        if plant_index is None:
            cols = slice(None)
            evaluator = self._all
        else:
            j = int(plant_index)
            cols = slice(j, j + 1)
            if j not in self._one:
                self._one[j] = Evaluator(rs.references, [rs.plants[j]], rs.noise_seeds[:, cols],
                                         chattering=self.chattering)
            evaluator = self._one[j]
        ev = evaluator(self.controllers(params_list))
        base = self.baseline.rmse_true[0][:, cols]
        ratio = np.minimum(run_ratios(ev.rmse_true, base[None]), DIVERGED_RATIO)  # (g, r, p, 3)
        return ratio.mean(axis=(1, 3)), ev

    def outcomes(self, per_plant: np.ndarray, ev: Evaluation,
                 plant_cols: slice | None = None) -> list[Outcome]:
        """Turn per-plant scores and their evaluation into outcomes."""
        cols = slice(None) if plant_cols is None else plant_cols
        agg = aggregate(per_plant, self.cvar_alpha)
        eff = np.mean(np.minimum(ev.effort_rms / self.baseline.effort_rms[0][:, cols][None],
                                 DIVERGED_RATIO), axis=(1, 2, 3))
        chat = None
        if ev.chattering is not None and self.baseline.chattering is not None:
            chat = np.mean(np.minimum(ev.chattering / self.baseline.chattering[0][:, cols][None],
                                      DIVERGED_RATIO), axis=(1, 2, 3))
        ratio = np.minimum(run_ratios(ev.rmse_true, self.baseline.rmse_true[0][:, cols][None]),
                           DIVERGED_RATIO)  # (g, r, p, 3)
        band = self.refset.band_of_curve()
        band_axis = np.full((ratio.shape[0], len(self.refset.band_names()), 3), np.nan)
        for b in range(band_axis.shape[1]):  # a band without curves stays NaN
            if np.any(band == b):
                band_axis[:, b] = ratio[:, band == b].mean(axis=(1, 2))
        feas = ev.feasible
        return [Outcome(float(agg[g]), per_plant[g].copy(), bool(feas[g]),
                        ev.infeasible_reason(g), ev.constraints(g), float(eff[g]),
                        None if chat is None else float(chat[g]), band_axis[g])
                for g in range(len(agg))]

    def __call__(self, params_list: Sequence[Mapping[str, float]]) -> list[Outcome]:
        """Score gain sets (Optuna parameter dicts) on the whole set in one batch."""
        if self.processes > 1:  # stage by stage, shared over the processes: the same outcomes
            return [o for o in self.bounded(params_list, None) if isinstance(o, Outcome)]
        per_plant, ev = self.per_plant_scores(params_list)
        return self.outcomes(per_plant, ev)

    def close(self) -> None:
        """Stop the helper processes (if any); the objective stays usable in this one."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def score_gains(self, gains_list: Sequence[Any]) -> list[Outcome]:
        """Score gain objects (e.g. the paper's) rather than parameter dicts."""
        return self([self.space.params_from_gains(g) for g in gains_list])

    def paper_outcome(self) -> Outcome:
        """Return the paper's gains' outcome, from the baseline's own runs (no new run).

        The baseline is SMC-NDO with the paper's gains on exactly these runs and
        noise seeds, so scoring the paper's gains would repeat it bit for bit:
        score 1.0, every ratio 1.
        """
        base = self.baseline
        ratio = np.minimum(run_ratios(base.rmse_true, base.rmse_true[0][None]), DIVERGED_RATIO)
        return self.outcomes(ratio.mean(axis=(1, 3)), base)[0]

    def stages(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Return the blocks of the (curve, plant) grid that :meth:`bounded` runs in turn.

        One block per speed band of the set, its curves on every plant, the
        bands in :data:`STAGE_BAND_ORDER` (the bands with the largest ratios
        first, so that a lower bound rises fastest; any order is exact).

        Returns
        -------
        list of (curves, plants)
            Index arrays into ``refset.references`` and ``refset.plants``;
            together they cover every run once.
        """
        if self._stages is None:
            names = self.refset.band_names()
            band = self.refset.band_of_curve()
            rank = {n: i for i, n in enumerate(STAGE_BAND_ORDER)}
            order = sorted(range(len(names)), key=lambda b: (rank.get(names[b], len(rank)), b))
            plants = np.arange(self.n_plants)
            self._stages = [(np.flatnonzero(band == b), plants) for b in order
                            if np.any(band == b)]
        return self._stages

    def _stage_evaluator(self, k: int) -> Evaluator:
        """Return the evaluator of stage ``k``'s curves on this process's share of plants."""
        if k not in self._stage_eval:
            curves, plants = self.stages()[k]
            mine = plant_shares(plants, self.processes)[0]
            rs = self.refset
            self._stage_eval[k] = Evaluator([rs.references[i] for i in curves],
                                            [rs.plants[j] for j in mine],
                                            rs.noise_seeds[np.ix_(curves, mine)],
                                            chattering=self.chattering)
        return self._stage_eval[k]

    def _run_stage(self, k: int, ctrls: list[Any],
                   params: list[Mapping[str, float]]) -> tuple[np.ndarray, ...]:
        """Run stage ``k`` for these gain sets, sharing its plants over the processes.

        Returns ``(rmse_true, rmse_measured, effort_rms, saturated, probe-out,
        diverged)``, shape (n_gains, n_curves, n_plants[, 3]).
        """
        if self.processes == 1:
            ev = self._stage_evaluator(k)(ctrls)
            return (ev.rmse_true, ev.rmse_measured, ev.effort_rms, ev.saturation_count,
                    ev.probe_out_count, ev.diverged)
        if self._pool is None:
            self._pool = PlantPool(self.space, self.refset, self.stages(), self.processes)
        self._pool.submit(k, params)  # the other shares run while this one does
        ev = self._stage_evaluator(k)(ctrls)
        parts = [(ev.rmse_true, ev.rmse_measured, ev.effort_rms, ev.saturation_count,
                  ev.probe_out_count, ev.diverged), *self._pool.results()]
        return tuple(np.concatenate([p[m] for p in parts], axis=2) for m in range(6))

    def bounded(self, params_list: Sequence[Mapping[str, float]], threshold: float | None,
                *, stop_infeasible: bool = False, band_limit: float | None = None,
                between: Callable[[list[int]], None] | None = None) -> list[Outcome | Stopped]:
        """Score gain sets stage by stage, stopping those that provably cannot win.

        After each stage but the last, a gain set stops if the lower bound of
        its score (:class:`Stopped`) exceeds ``threshold`` by more than
        :data:`BOUND_MARGIN`; with ``stop_infeasible``, if a run evaluated
        violates a constraint (the full set would be infeasible); with
        ``band_limit``, if the lower bound of its mean ratio on one band and
        axis exceeds the limit. A gain set that runs every stage gets exactly
        the :class:`Outcome` that :meth:`__call__` gives it: every run is
        independent of the others in its batch.

        Parameters
        ----------
        params_list : sequence of dict
        threshold : float or None
            No bound test if None.
        stop_infeasible : bool
        band_limit : float or None
        between : callable, optional
            Called with the indices of the gain sets still running between two
            stages (a heartbeat: each stage is one compiled call).

        Returns
        -------
        list of Outcome or Stopped
            One per gain set, in order.
        """
        if self.chattering:
            raise ValueError("bounded evaluation needs chattering=False (the chattering is "
                             "summed chunk by chunk, in an order that depends on the batch)")
        n = len(params_list)
        rs = self.refset
        nr, npl = len(rs.references), len(rs.plants)
        rt = np.zeros((n, nr, npl, 3))
        rm = np.zeros_like(rt)
        ef = np.zeros_like(rt)
        sat = np.zeros((n, nr, npl), dtype=np.int64)
        probe = np.zeros_like(sat)
        div = np.zeros((n, nr, npl), dtype=bool)
        done = np.zeros((nr, npl), dtype=bool)
        ctrls = self.controllers(params_list)
        base = self.baseline.rmse_true[0]
        band = rs.band_of_curve()
        n_band = np.bincount(band, minlength=len(rs.band_names()))
        alive = list(range(n))
        out: list[Outcome | Stopped | None] = [None] * n
        stages = self.stages()
        for k, (curves, plants) in enumerate(stages):
            arrs = self._run_stage(k, [ctrls[i] for i in alive],
                                   [params_list[i] for i in alive])
            ix = np.ix_(alive, curves, plants)
            rt[ix], rm[ix], ef[ix], sat[ix], probe[ix], div[ix] = arrs
            done[np.ix_(curves, plants)] = True
            if k == len(stages) - 1:
                break
            a = np.asarray(alive)
            ratio = np.minimum(run_ratios(rt[a], base[None]), DIVERGED_RATIO)  # 0 where not yet run
            lb = aggregate(ratio.mean(axis=(1, 3)), self.cvar_alpha)
            bad = div[a] | (sat[a] > 0) | (probe[a] > 0)
            band_lb = np.full((len(a), len(n_band), 3), np.nan)  # NaN: a band with no curve
            for b in range(len(n_band)):
                if n_band[b]:
                    band_lb[:, b] = ratio[:, band == b].sum(axis=(1, 2)) / (n_band[b] * npl)
            still = []
            for m, i in enumerate(alive):
                why = None
                if threshold is not None and lb[m] > threshold * (1.0 + BOUND_MARGIN):
                    why = "bound"
                elif stop_infeasible and bad[m].any():
                    why = "infeasible"
                elif band_limit is not None and np.nanmax(band_lb[m]) > band_limit * (
                        1.0 + BOUND_MARGIN):
                    why = "band"
                if why is None:
                    still.append(i)
                    continue
                cons = [float(np.count_nonzero(div[i])), float(sat[i].sum()),
                        float(probe[i].sum())]
                out[i] = Stopped(float(lb[m]), k + 1, int(done.sum()), cons, why, band_lb[m])
            alive = still
            if not alive:
                break
            if between is not None:
                between(list(alive))
        if alive:
            a = np.asarray(alive)
            ev = Evaluation(rt[a], rm[a], ef[a], None, sat[a], probe[a], div[a])
            per_plant = np.minimum(run_ratios(ev.rmse_true, base[None]),
                                   DIVERGED_RATIO).mean(axis=(1, 3))
            for i, o in zip(alive, self.outcomes(per_plant, ev), strict=True):
                out[i] = o
        return [o for o in out if o is not None]
