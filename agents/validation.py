"""Validation of a residual agent on the docs/model.md §7 validation curves.

The curves are ``random`` curves of the validation split (seeds 10 000 to
19 999, never a test shape), in groups:

- ``curves="bands"``: one group per speed band of
  :data:`ztt_env.protocol.SPEED_BANDS` (``very_slow``, ``slow``, ``medium``,
  ``fast``, ``fast20``, ``fast50``), the bands that span the test shapes'
  definitions, from the sensor-floor regime of the ×1 test shapes to the
  logo's strokes at ×50;
- ``curves="bands+moves"`` (the default): those and ``moves``, the
  rest-to-rest moves of :data:`ztt_env.protocol.MOVES_BAND` (3.3 ms to 0.5 s);
- ``curves="single"``: ``"train"`` curves of the training spread
  (``reference_options``), ``"slow"`` curves (frequencies divided by
  :data:`SLOW_FACTOR`) and ``"fast"`` curves (frequencies times
  :data:`FAST_FACTOR`).

A checkpoint that hurts any axis in any group but the training spread by
more than :data:`LIMIT` is not admissible (with bands: in any group), nor one
under which any validation run diverged or saturated its actuators on more
samples than its base controller alone on the same curve and noise. The score
of a group is the mean over its curves and axes of the agent's true-pose RMSE
divided by its base controller's on the same curve and noise (1.0 = no
change; lower is better), an axis's score in a group the mean over the
group's curves; the selection score is the mean of the groups' scores. The
ratios and means are those of the §7 score (:mod:`ztt_env.score`), with the
agent's base controller as the reference run.

The guard is per axis because a mean over the axes lets an axis that gains
hide one that loses: the first in-loop fit of the default agent scored 0.77
on validation while its Z error on the ``moves`` curves was 1.16 times its
base's, and the paper's table reports every axis.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents import rollout  # rollout.simulate_agent_batch, looked up per call (tests swap it)
from agents.config import AgentConfig
from agents.curves import band_options, curve_bands
from baselines import simulate_batch
from ztt_env.metrics import ZERO_GUARD
from ztt_env.paper import AXIS_NAMES as AXIS_NAME_OF
from ztt_env.params import StageParams
from ztt_env.protocol import VALIDATION_NOISE_SEED, random_references, reference_seeds
from ztt_env.references import SHAPE_OPTIONS
from ztt_env.score import run_ratios, score

__all__ = ["SLOW_FACTOR", "FAST_FACTOR", "LIMIT", "GROUPS", "AXIS_NAMES", "group_options",
           "axes_to_switch_off", "Validator", "refusal"]

#: The slow group's frequencies are the training spread's divided by this (``single``).
SLOW_FACTOR = 10.0
#: The fast group's frequencies are the training spread's times this (``single``).
FAST_FACTOR = 2.0
#: A checkpoint whose score on any axis in a guarded group exceeds this is not admissible.
LIMIT = 1.02
#: The groups of ``curves="single"``.
GROUPS = ("train", "slow", "fast")
#: Sensor-noise seed of the validation runs (the protocol's).
NOISE_SEED = VALIDATION_NOISE_SEED
#: The axes' names in the validation lines.
AXIS_NAMES = tuple(AXIS_NAME_OF.values())


def group_options(cfg: AgentConfig) -> dict[str, dict[str, Any]]:
    """Return the ``random``-curve options of each validation group of ``cfg``, by name."""
    if curve_bands(cfg) is not None:
        return band_options(cfg)
    out = {}
    for g, f in (("train", 1.0), ("slow", 1.0 / SLOW_FACTOR), ("fast", FAST_FACTOR)):
        opt = {**dict(SHAPE_OPTIONS["random"]), **cfg.reference_options}
        opt["min_freq"] = float(opt["min_freq"]) * f
        opt["max_freq"] = float(opt["max_freq"]) * f
        out[g] = opt
    return out


def axes_to_switch_off(scores: dict[str, Any]) -> list[int]:
    """Return the axes whose residual to switch off after a refused fit ([]: none).

    A fit refused only on some axes (:meth:`Validator.score`'s ``harmed_axes``,
    one or two of the three) is validated again with those axes' residuals at
    zero: the other axes may gain without them.

    Parameters
    ----------
    scores : dict
        A result of :meth:`Validator.score`.

    Returns
    -------
    list of int
        The harmed axes, or [] if the fit was admissible or hurt every axis.
    """
    off = [int(a) for a in scores.get("harmed_axes", [])]
    return off if not scores["admissible"] and 0 < len(off) < 3 else []


class Validator:
    """Scores agents of ``cfg`` on fixed validation curves (base runs computed once).

    Parameters
    ----------
    cfg : AgentConfig
        ``val_curves`` curves per group, of ``episode_duration`` seconds.
    """

    #: The plant the curves run on (None: the paper's stage; set from the config).
    plant: StageParams | None = None

    def __init__(self, cfg: AgentConfig) -> None:
        self.cfg = cfg
        m = cfg.val_curves
        #: The options of each group's curves, by group name.
        self.options = group_options(cfg)
        #: The groups whose score must stay within :data:`LIMIT`.
        self.guarded = [g for g in self.options if g != "train"]  # "train": single's own spread
        seeds = reference_seeds("validation", len(self.options) * m, seed=cfg.seed)
        self.groups: dict[str, list[Any]] = {
            g: random_references("validation", seeds[j * m:(j + 1) * m],
                                 duration=cfg.episode_duration, **opt)
            for j, (g, opt) in enumerate(self.options.items())}
        self.seeds = [int(s) for s in seeds]
        ctrl = cfg.controller()
        self.plant = cfg.nominal_plant()
        runs = {g: [simulate_batch(r, ctrl, self.plant, seeds=[NOISE_SEED]) for r in refs]
                for g, refs in self.groups.items()}
        #: Per group, the base controller's true-pose RMSE per curve, shape (m, 3) [SI].
        self.base = {g: np.array([b.rmse_true[0] for b in bs]) for g, bs in runs.items()}
        #: Per group, the base controller's saturated-sample count per curve, shape (m,).
        self.base_saturation = {g: np.array([int(b.saturation_count[0]) for b in bs])
                                for g, bs in runs.items()}

    def references(self) -> list[Any]:
        """Return every validation curve, group after group in the order of :attr:`groups`."""
        return [r for g in self.groups for r in self.groups[g]]

    def score(self, agent: Any) -> dict[str, Any]:
        """Scores of ``agent`` (an agent of :mod:`agents.linear` or :mod:`agents.rl`).

        Returns
        -------
        dict
            One score per group (by its name), ``"score"`` (their mean),
            ``"axes"`` (per group, the score of each axis Z, θx, θy),
            ``"harmed_axes"`` (the axes whose score exceeds :data:`LIMIT` in a
            guarded group), ``"diverged"`` (runs that diverged), ``"saturation"`` and
            ``"base_saturation"`` (saturated samples summed over the runs,
            agent and base), ``"saturated_more"`` (runs where the agent
            saturated on more samples than its base) and ``"admissible"``
            (every axis of every guarded group <= :data:`LIMIT`, no run
            diverged, none saturated more than its base).
        """
        refs = self.references()
        return self.scores_of(rollout.simulate_agent_batch(agent, refs, self.plant,
                                                           [NOISE_SEED] * len(refs)))

    def policy_batch(self, policy: Any, env_kwargs: dict[str, Any] | None = None) -> Any:
        """Run a policy ``obs -> action`` over the config's base on every validation curve.

        Parameters
        ----------
        policy : callable
            ``obs`` (n_runs, obs_dim) -> actions (n_runs, 3) in [-1, 1], the
            observation and action of ``ZTTStage-v2``.
        env_kwargs : dict, optional
            The env's keyword arguments the policy trained with
            (:func:`agents.rollout.policy_env_kwargs`).

        Returns
        -------
        baselines.BatchResult
            One run per curve of :meth:`references`, noise seed :data:`NOISE_SEED`.
        """
        refs = self.references()
        return rollout.simulate_policy_batch(policy, self.cfg.controller(), refs, self.plant,
                                             [NOISE_SEED] * len(refs), env_kwargs=env_kwargs)

    def score_policy(self, policy: Any, env_kwargs: dict[str, Any] | None = None
                     ) -> dict[str, Any]:
        """Scores of a policy ``obs -> action`` over the config's base, as :meth:`score`'s.

        Parameters are those of :meth:`policy_batch`.
        """
        return self.scores_of(self.policy_batch(policy, env_kwargs))

    def scores_of(self, batch: Any, base: dict[str, np.ndarray] | None = None
                  ) -> dict[str, Any]:
        """Scores of the runs ``batch`` on :meth:`references` (:meth:`score`'s dict).

        Parameters
        ----------
        batch : baselines.BatchResult
            One run per curve of :meth:`references`, in their order.
        base : dict, optional
            Per group, the true-pose RMSE (m, 3) [SI] the scores divide by
            (default :attr:`base`, the base controller's); the guard against
            saturation compares with the base controller's in any case.
        """
        base = self.base if base is None else base
        out: dict[str, Any] = {}
        names = list(self.groups)
        rm = batch.rmse_true
        base_sat = np.concatenate([self.base_saturation[g] for g in names])
        sat = np.asarray(batch.saturation_count, dtype=np.int64)
        k = 0
        axes: dict[str, list[float]] = {}
        for g in names:
            m = len(self.groups[g])
            ratio = run_ratios(rm[k:k + m], np.maximum(base[g], ZERO_GUARD))  # (m, 3)
            k += m
            out[g] = score(ratio) if np.all(np.isfinite(ratio)) else float("inf")
            # an axis with a non-finite ratio on any curve (a diverged run) scores inf
            axes[g] = [score(ratio[:, a]) if np.all(np.isfinite(ratio[:, a]))
                       else float("inf") for a in range(3)]
        out["score"] = float(np.mean([out[g] for g in names]))
        out["axes"] = axes
        out["harmed_axes"] = [a for a in range(3)
                              if any(not axes[g][a] <= LIMIT for g in self.guarded)]
        out["diverged"] = int(np.sum(batch.diverged))
        out["saturation"] = int(np.sum(sat))
        out["base_saturation"] = int(np.sum(base_sat))
        out["saturated_more"] = int(np.sum(sat > base_sat))
        # every axis within LIMIT implies the group's mean over the axes is
        out["admissible"] = bool(not out["harmed_axes"]
                                 and out["diverged"] == 0 and out["saturated_more"] == 0)
        return out

    def by_group(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """Split per-run rows (in the order of :meth:`references`) into the groups."""
        out, k = {}, 0
        for g, refs in self.groups.items():
            out[g] = np.asarray(values)[k:k + len(refs)]
            k += len(refs)
        return out

    def describe(self, scores: dict[str, Any]) -> str:
        """Return a result of :meth:`score` as one line (the score, each group's, a refusal).

        Parameters
        ----------
        scores : dict
            A result of :meth:`score`.

        Returns
        -------
        str
            E.g. ``"score 0.8123 (slow 0.7011, fast 0.9235, rejected, Z hurt)"``.
        """
        groups = ", ".join(f"{g} {scores[g]:.4f}" for g in self.groups)
        hurt = "".join(f", {AXIS_NAMES[a]} hurt" for a in scores["harmed_axes"])
        refused = "" if scores["admissible"] else ", rejected" + hurt
        return f"score {scores['score']:.4f} ({groups}{refused})"


def refusal(scores: dict[str, Any]) -> str:
    """Return why a result of :meth:`Validator.score` is not admissible, as one phrase.

    Each hurt axis at its worst group, then the runs that diverged or saturated more than
    the base; empty for an admissible result.
    """
    parts = []
    for a in scores["harmed_axes"]:
        g = max(scores["axes"], key=lambda g, a=a: scores["axes"][g][a])
        parts.append(f"{AXIS_NAMES[a]} {scores['axes'][g][a]:.3f} on {g}")
    if scores["diverged"]:
        parts.append(f"{scores['diverged']} runs diverged")
    if scores["saturated_more"]:
        parts.append(f"{scores['saturated_more']} runs saturated more than the base")
    return ", ".join(parts)
