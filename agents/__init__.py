"""Agents of the ztt toolkit: residual RL on top of the paper's controllers.

Needs the ``rl`` extra (``pip install "ztt[rl]"``: stable-baselines3 and
torch). Importing :mod:`agents` alone does not import them; the names below
load their module (and so SB3 and torch) on first use.

- :class:`~agents.sb3_vec_env.ZTTStageSB3VecEnv`: SB3 ``VecEnv`` over
  :class:`~ztt_env.envs.ZTTStageVectorEnv` with SB3's same-step reset.
- :func:`~agents.sb3_vec_env.make_sb3_vec_env`: build one (in a ``VecMonitor``).
- :class:`~agents.config.AgentConfig`: what defines a residual agent's training run.
- :func:`~agents.io.load_agent`: load a trained agent (``"default"``: the shipped one).
- :func:`~agents.rollout.simulate_agent`, :func:`~agents.rollout.simulate_agent_batch`:
  run an agent as :func:`baselines.simulate` / :func:`baselines.simulate_batch` run
  a controller.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {"ZTTStageSB3VecEnv": "agents.sb3_vec_env", "make_sb3_vec_env": "agents.sb3_vec_env",
         "AgentConfig": "agents.config", "load_agent": "agents.io",
         "simulate_agent": "agents.rollout", "simulate_agent_batch": "agents.rollout"}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    """Import SB3-dependent names lazily (they pull in stable-baselines3 and torch)."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
