"""A loop for a plan: SMC-NDO gains tuned with the planned feed-forward in place.

With a plan learned in an accurate twin (:mod:`baselines.plan`), the feedback no longer
does the tracking: what is left on the plant is the error the loop makes of the sensor's
noise along the trajectory, plus what the plan's learning could not remove in the twin.
Both depend on the gains, so a gain set is scored with the plan in place
(:class:`PlanObjective`): on each curve, a plan learned in the plant's noise-free copy
(every trial in simulation, as ``ztt plan`` learns in a twin), then the plan on the plant
with sensor noise; the score is the true-pose RMSE over the tuned base alone on the same
run (mean over runs and axes, :func:`ztt_env.score.score`). A gain set that diverges,
saturates or leaves the probes' range on a curve without the plan is rejected before
any learning.

The three axes' loops are nearly independent (the stage's cross-coupling is small), so
each axis's gains are searched by a study of their own, scored by that axis's ratio,
while every evaluation runs the three axes together (``benchmarks/ship_plan_gains.py``).
Trials are scored on training curves and plants; the candidates are judged by a
:class:`PlanObjective` on validation curves of other plants; nothing of the test set
enters (docs/model.md §7).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from baselines import Controller, SMCNDOGains, make_controller
from baselines.evaluate import Evaluator
from baselines.plan import plan_feedforward, run_planned
from tuning.objective import BANDS, Band, reference_set, validation_plant_seed
from tuning.space import default_space
from ztt_env.paper import AXES
from ztt_env.score import run_ratios, score

__all__ = ["PlanObjective", "PlanScore", "PER_AXIS", "plan_space", "controller_of",
           "axis_params", "SPAN_BELOW", "SPAN_ABOVE"]

#: The tuner's per-axis SMC-NDO space: its ``<gain>_<axis>`` parameter names, and the
#: conversions ``gains_from_params`` / ``params_from_gains`` the search uses (its ranges
#: are :func:`plan_space`'s own).
PER_AXIS = default_space("smc_ndo")


@dataclass(frozen=True)
class PlanScore:
    """A gain set's score with the plan in place.

    Attributes
    ----------
    score : float
        Mean over runs and axes of the true-RMSE ratio to the tuned base alone
        (``inf`` if infeasible).
    per_axis : numpy.ndarray, shape (3,)
        Mean over runs, per axis.
    band_axis : numpy.ndarray, shape (n_bands, 3)
        Mean over a band's runs, per band and axis.
    feasible : bool
    reason : str or None
        Why not feasible.
    """

    score: float
    per_axis: np.ndarray
    band_axis: np.ndarray
    feasible: bool
    reason: str | None

    @classmethod
    def infeasible(cls, n_bands: int, reason: str) -> PlanScore:
        """Return the score of an infeasible gain set (every ratio ``inf``)."""
        return cls(np.inf, np.full(3, np.inf), np.full((n_bands, 3), np.inf), False, reason)


class PlanObjective:
    """Score gain sets with a plan in place on one split's curves (the module docstring).

    Parameters
    ----------
    base : Controller
        The tuned base alone, which the ratios divide by.
    split : {"train", "validation"}
    n_curves, n_plants : int
        Curves (curve ``i`` in band ``i mod len(bands)``) and plants (the nominal first).
    seed : int
        Seed of the curves, plants and noise seeds (validation: plants of their own).
    bands : sequence of Band, optional
        Default the tuner's (:data:`tuning.objective.BANDS`).
    """

    def __init__(self, base: Controller, split: str = "train", n_curves: int = 6,
                 n_plants: int = 2, seed: int = 0, bands: Sequence[Band] = BANDS) -> None:
        pseed = validation_plant_seed(seed) if split == "validation" else None
        self.set = reference_set(split, n_curves, n_plants, seed=seed, plant_seed=pseed,
                                 bands=bands)
        self.faults = Evaluator(self.set.references, self.set.plants, self.set.noise_seeds)
        self.base_rmse = self.faults([base]).rmse_true[0]
        self.band = self.set.band_of_curve()
        self.bands = self.set.band_names()

    def __call__(self, controller: Controller,
                 progress: Callable[[int, int], None] | None = None) -> PlanScore:
        """Score one gain set (its plans learned and run one curve and plant at a time)."""
        reason = self.faults([controller]).infeasible_reason(0)
        nb = len(self.bands)
        if reason is not None:
            return PlanScore.infeasible(nb, f"without a plan: {reason}")
        refs, plants = self.set.references, self.set.plants
        rt = np.zeros((len(refs), len(plants), 3))
        for i, ref in enumerate(refs):
            for j, p in enumerate(plants):
                plan = plan_feedforward(ref, controller, p)
                res = run_planned(ref, controller, p, plan.offset, plan.effort,
                                  seed=int(self.set.noise_seeds[i, j]))
                if res.diverged:
                    return PlanScore.infeasible(nb, "diverged with its plan")
                rt[i, j] = res.metrics.rmse_true
                if progress is not None:
                    progress(i * len(plants) + j + 1, len(refs) * len(plants))
        ratios = run_ratios(rt, self.base_rmse)
        band_axis = np.array([ratios[self.band == b].mean(axis=(0, 1)) for b in range(nb)])
        return PlanScore(score(ratios), ratios.mean(axis=(0, 1)), band_axis, True, None)


#: How far below and above the tuned gains the search goes, per gain and axis [-].
SPAN_BELOW, SPAN_ABOVE = 30.0, 3.0


def plan_space(tuned: SMCNDOGains) -> dict[str, Any]:
    """Return Optuna distributions per gain and axis around ``tuned`` (log-uniform).

    Each gain of each axis (``<gain>_<axis>``) from ``tuned / SPAN_BELOW`` to
    ``tuned * SPAN_ABOVE``: a loop that passes less noise has lower gains somewhere,
    and the tuned gains are a loop that already runs every band.
    """
    import optuna

    return {f"{f.name}_{ax}": optuna.distributions.FloatDistribution(
                v / SPAN_BELOW, v * SPAN_ABOVE, log=True)
            for f in fields(tuned) for ax, v in zip(AXES, getattr(tuned, f.name), strict=True)}


def axis_params(params: dict[str, float], ax: str) -> dict[str, float]:
    """Return the parameters of one axis (``<gain>_<ax>``) of a trial's parameters."""
    return {k: v for k, v in params.items() if k.endswith(f"_{ax}")}


def controller_of(params: dict[str, float]) -> Controller:
    """Build the SMC-NDO of a trial's parameters."""
    return make_controller("smc_ndo", SMCNDOGains(**PER_AXIS.gains_from_params(params)))
