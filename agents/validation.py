"""Validation of a residual agent on the docs/model.md §7 validation curves.

Three groups of ``random`` curves from the validation split (seeds 10 000 to
19 999, never a test shape): ``"train"`` curves of the training spread,
``"slow"`` curves (frequencies divided by :data:`SLOW_FACTOR`), where the
base controller sits at the sensor-noise floor as on the ×1 test shapes, and
``"fast"`` curves (frequencies times :data:`FAST_FACTOR`), content beyond the
training band, where a correction that does not generalise shows. A
checkpoint that hurts on the slow or the fast group by more than
:data:`LIMIT` is not admissible, nor one under which any validation run
diverged or saturated its actuators on more samples than its base controller
alone on the same curve and noise. The score of a group is the mean over its
curves and axes of the agent's true-pose RMSE divided by its base
controller's on the same curve and noise (1.0 = no change; lower is better);
the selection score is the mean of the groups' scores.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.config import AgentConfig

__all__ = ["SLOW_FACTOR", "FAST_FACTOR", "LIMIT", "GROUPS", "Validator"]

#: The slow group's frequencies are the training spread's divided by this.
SLOW_FACTOR = 10.0
#: The fast group's frequencies are the training spread's times this.
FAST_FACTOR = 2.0
#: A checkpoint whose slow- or fast-group score exceeds this is not admissible.
LIMIT = 1.02
GROUPS = ("train", "slow", "fast")
#: Sensor-noise seed of the validation runs.
NOISE_SEED = 0


def _options(cfg: AgentConfig, group: str) -> dict[str, Any]:
    from ztt_env.references import SHAPE_OPTIONS

    opt = {**dict(SHAPE_OPTIONS["random"]), **cfg.reference_options}
    f = {"train": 1.0, "slow": 1.0 / SLOW_FACTOR, "fast": FAST_FACTOR}[group]
    opt["min_freq"] = float(opt["min_freq"]) * f
    opt["max_freq"] = float(opt["max_freq"]) * f
    return opt


class Validator:
    """Scores agents of ``cfg`` on fixed validation curves (base runs computed once).

    Parameters
    ----------
    cfg : AgentConfig
        ``val_curves`` curves per group, of ``episode_duration`` seconds.
    """

    def __init__(self, cfg: AgentConfig) -> None:
        from baselines import simulate_batch
        from ztt_env.protocol import random_references, reference_seeds

        self.cfg = cfg
        m = cfg.val_curves
        seeds = reference_seeds("validation", len(GROUPS) * m, seed=cfg.seed)
        self.groups: dict[str, list[Any]] = {
            g: random_references("validation", seeds[j * m:(j + 1) * m],
                                 duration=cfg.episode_duration, **_options(cfg, g))
            for j, g in enumerate(GROUPS)}
        self.seeds = [int(s) for s in seeds]
        ctrl = cfg.controller()
        runs = {g: [simulate_batch(r, ctrl, seeds=[NOISE_SEED]) for r in refs]
                for g, refs in self.groups.items()}
        #: Per group, the base controller's true-pose RMSE per curve, shape (m, 3) [SI].
        self.base = {g: np.array([b.rmse_true[0] for b in bs]) for g, bs in runs.items()}
        #: Per group, the base controller's saturated-sample count per curve, shape (m,).
        self.base_saturation = {g: np.array([int(b.saturation_count[0]) for b in bs])
                                for g, bs in runs.items()}

    def score(self, agent: Any) -> dict[str, float]:
        """Scores of ``agent`` (a :class:`~agents.io.ResidualAgent`).

        Returns
        -------
        dict
            ``"train"``, ``"slow"``, ``"fast"`` (group scores), ``"score"``
            (their mean), ``"diverged"`` (runs that diverged), ``"saturation"``
            and ``"base_saturation"`` (saturated samples summed over the runs,
            agent and base), ``"saturated_more"`` (runs where the agent
            saturated on more samples than its base) and ``"admissible"``
            (slow and fast <= :data:`LIMIT`, no run diverged, none saturated
            more than its base).
        """
        from agents.rollout import simulate_agent_batch

        out: dict[str, Any] = {}
        names = list(self.groups)
        refs = [r for g in names for r in self.groups[g]]
        batch = simulate_agent_batch(agent, refs, None, [NOISE_SEED] * len(refs))
        rm = batch.rmse_true
        base_sat = np.concatenate([self.base_saturation[g] for g in names])
        sat = np.asarray(batch.saturation_count, dtype=np.int64)
        k = 0
        for g in names:
            m = len(self.groups[g])
            ratio = rm[k:k + m] / np.maximum(self.base[g], 1e-30)
            k += m
            out[g] = float(np.mean(ratio)) if np.all(np.isfinite(ratio)) else float("inf")
        out["score"] = float(np.mean([out[g] for g in GROUPS]))
        out["diverged"] = int(np.sum(batch.diverged))
        out["saturation"] = int(np.sum(sat))
        out["base_saturation"] = int(np.sum(base_sat))
        out["saturated_more"] = int(np.sum(sat > base_sat))
        out["admissible"] = bool(out["slow"] <= LIMIT and out["fast"] <= LIMIT
                                 and out["diverged"] == 0 and out["saturated_more"] == 0)
        return out
