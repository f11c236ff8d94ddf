"""The env an agent trains on: its measured settings and the env's keyword arguments.

Settings that depend on measurements are resolved once, at the start of a run,
and saved with the agent (``env_settings``): the residual scale (the env's
default for the base controller unless given) and the per-axis reward weights
``1 / e_base²``, from the base controller's true-pose RMSE on training curves,
so that the reward counts each axis's error relative to what the base achieves
there (the score of docs/model.md §7 is a per-axis ratio to the base).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.config import AgentConfig
from agents.curves import band_options, curve_bands, training_curves
from baselines import simulate_batch
from ztt_env.envs.defaults import default_cancel_effort, default_residual_scale
from ztt_env.loop.features import ERROR_SCALE
from ztt_env.metrics import ZERO_GUARD
from ztt_env.params import RandomizationSpec
from ztt_env.protocol import reference_seeds

__all__ = ["resolve_settings", "env_kwargs", "default_bound", "BOUND_FACTOR", "N_WEIGHT_CURVES"]

#: Training curves on which the reward weights are measured.
N_WEIGHT_CURVES = 8
#: With ``init="lstsq"`` (and for the linear agent) the default bound is this many times
#: the base's cancelling effort (:data:`ztt_env.envs.defaults.CANCEL_EFFORT`). Chosen on
#: validation curves (docs/agents.md): with it the fitted feed-forward lowered the error in
#: every speed band, where twice the linear fit's peak left θy at the env's default and
#: the fit at 0.88 of the base.
BOUND_FACTOR = 3.0


def default_bound(cfg: AgentConfig) -> tuple[float, float, float]:
    """Return the bound of ``cfg`` when ``residual_scale`` is not given [effort units], (3,).

    The env's default for the base controller (exploration-safe); with
    ``init="lstsq"`` or the linear agent :data:`BOUND_FACTOR` times the base's
    cancelling effort (a fitted law asks for more than the base's own error).
    """
    name = cfg.controller()
    if cfg.init == "lstsq" or cfg.algo == "linear":  # a fitted law asks for more
        s = BOUND_FACTOR * np.asarray(default_cancel_effort(name), dtype=float)
    else:  # the env's own default for this base (TaskConfig takes it from the same table)
        s = np.asarray(default_residual_scale(name), dtype=float)
    return tuple(float(x) for x in s)  # type: ignore[return-value]


def _base_reward_weights(cfg: AgentConfig) -> tuple[float, float, float]:
    refs = training_curves(cfg, reference_seeds("train", N_WEIGHT_CURVES, seed=cfg.seed))
    ctrl = cfg.controller()
    ms = np.zeros(3)
    for r in refs:
        ms += np.mean(simulate_batch(r, ctrl, seeds=0).rmse_true ** 2, axis=0)
    # the env's reward divides each axis by ERROR_SCALE² before weighting
    w = 1.0 / np.maximum(ms / len(refs) / ERROR_SCALE**2, ZERO_GUARD)
    w = w / w.sum()
    return tuple(float(x) for x in w)  # type: ignore[return-value]


def resolve_settings(cfg: AgentConfig) -> dict[str, Any]:
    """Resolve the measured env settings of ``cfg`` (JSON-serialisable).

    Returns
    -------
    dict
        ``residual_scale`` (3,) [effort units; :func:`default_bound` unless
        given] and ``reward_weights`` (3,).
    """
    rs = cfg.residual_scale if cfg.residual_scale is not None else default_bound(cfg)
    rw = cfg.reward_weights if cfg.reward_weights is not None else _base_reward_weights(cfg)
    return {"residual_scale": [float(x) for x in rs], "reward_weights": [float(x) for x in rw]}


def env_kwargs(cfg: AgentConfig, settings: dict[str, Any], **overrides: Any) -> dict[str, Any]:
    """Keyword arguments of :class:`ztt_env.envs.ZTTStageVectorEnv` for ``cfg``.

    With bands (:func:`agents.curves.curve_bands`), ``reference_options`` is a
    list of one option set per band (sub-env ``i`` draws in band ``i mod
    n_bands``), which only the vector env takes; give a ``reference=``
    override (or ``curves="single"``) for the single env. A batch whose
    ``n_envs`` is not a multiple of the number of bands weighs the bands unevenly.

    Parameters
    ----------
    cfg : AgentConfig
    settings : dict
        From :func:`resolve_settings`.
    **overrides
        Replace entries (e.g. ``reference=`` for evaluation).

    Returns
    -------
    dict
    """
    kw: dict[str, Any] = {
        "reference": "random", "base_controller": cfg.controller(),
        "residual_scale": tuple(settings["residual_scale"]),
        "reward_weights": tuple(settings["reward_weights"]),
        "action_penalty": cfg.action_penalty, "control_decimation": cfg.control_decimation,
        "lookahead": tuple(cfg.lookahead), "episode_duration": cfg.episode_duration,
        "randomize": RandomizationSpec() if cfg.randomize else None,
        "plant_params": cfg.nominal_plant(),
    }
    if curve_bands(cfg) is not None:  # sub-env i draws its episodes in band i mod n_bands
        kw["reference_options"] = list(band_options(cfg).values())
    elif cfg.reference_options:
        kw["reference_options"] = dict(cfg.reference_options)
    kw.update(overrides)
    return kw
