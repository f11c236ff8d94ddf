"""The shaped SB3 batch a residual learner trains on, built from its config."""

from __future__ import annotations

from typing import Any

from agents.config import AgentConfig
from agents.env_settings import env_kwargs
from agents.layout import env_layout
from agents.rl.features import feature_index, model_features
from agents.rl.shaping import ResidualShaping
from agents.rl.vec_env import make_sb3_vec_env, native_env

__all__ = ["make_training_env"]


def make_training_env(cfg: AgentConfig, settings: dict[str, Any]) -> ResidualShaping:
    """Build the shaped SB3 batch of ``cfg.n_envs`` native sub-envs (train split curves).

    Parameters
    ----------
    cfg : AgentConfig
    settings : dict
        From :func:`agents.env_settings.resolve_settings`.

    Returns
    -------
    agents.rl.shaping.ResidualShaping
        Over :func:`agents.rl.vec_env.make_sb3_vec_env` (``VecMonitor`` inside);
        :func:`agents.rl.vec_env.native_env` finds the native env under it.
    """
    venv = make_sb3_vec_env(cfg.n_envs, seed=cfg.seed, **env_kwargs(cfg, settings))
    native = native_env(venv)
    idx = feature_index(env_layout(native), model_features(cfg.features, cfg.critic_view))
    return ResidualShaping(venv, idx, cfg.rate_penalty,
                           native=native if cfg.relative_reward else None)
