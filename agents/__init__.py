"""Agents of the ztt toolkit: residual policies on top of the paper's controllers.

The package is split by job:

- shared by every agent (no torch): :mod:`agents.config` (what defines a
  run), :mod:`agents.hyper` (the learners' defaults and the fit's budget),
  :mod:`agents.curves` (training curves), :mod:`agents.env_settings` (the
  env an agent trains on), :mod:`agents.layout` (the observation layout
  signature), :mod:`agents.least_squares` (the fits' damped least-squares
  step), :mod:`agents.rollout` (an agent's closed-loop runs),
  :mod:`agents.validation` (scores on the validation curves),
  :mod:`agents.json_files` (the JSON records) and :mod:`agents.store`
  (loading either kind of agent);
- :mod:`agents.linear`: the linear residual law fitted in the compiled loop
  (``ztt train``'s default; no torch);
- :mod:`agents.rl`: the SB3 learners, their env adapter and training loop
  (the ``rl`` extra: ``pip install "ztt[rl]"``, stable-baselines3 and torch).

Importing :mod:`agents` alone imports none of them; the names below load
their module on first use (those of :mod:`agents.rl` load SB3 and torch):

- :class:`~agents.rl.vec_env.ZTTStageSB3VecEnv`: SB3 ``VecEnv`` over
  :class:`~ztt_env.envs.ZTTStageVectorEnv` with SB3's same-step reset.
- :func:`~agents.rl.vec_env.make_sb3_vec_env`: build one (in a ``VecMonitor``).
- :class:`~agents.config.AgentConfig`: what defines a residual agent's training run.
- :func:`~agents.store.load_agent`: load a trained agent (``"default"``: the shipped one).
- :func:`~agents.rl.agent.load_sb3_agent`: load an SB3 agent's directory.
- :func:`~agents.rollout.simulate_agent`, :func:`~agents.rollout.simulate_agent_batch`:
  run an agent as :func:`baselines.simulate` / :func:`baselines.simulate_batch` run
  a controller.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {"ZTTStageSB3VecEnv": "agents.rl.vec_env", "make_sb3_vec_env": "agents.rl.vec_env",
         "AgentConfig": "agents.config", "load_agent": "agents.store",
         "load_sb3_agent": "agents.rl.agent",
         "simulate_agent": "agents.rollout", "simulate_agent_batch": "agents.rollout"}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    """Import a public name's module on first use (those of ``agents.rl`` pull SB3, torch)."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
