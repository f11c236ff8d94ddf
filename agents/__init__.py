"""Agents of the ztt toolkit: Stable-Baselines3 training on the native stage batch.

Needs the ``rl`` extra (``pip install "ztt[rl]"``: stable-baselines3 and
torch). Importing :mod:`agents` alone does not import them; the names below
load :mod:`agents.sb3_vec_env` (and so SB3 and torch) on first use.

- :class:`~agents.sb3_vec_env.ZTTStageSB3VecEnv`: SB3 ``VecEnv`` over
  :class:`~ztt_env.envs.ZTTStageVectorEnv` with SB3's same-step reset.
- :func:`~agents.sb3_vec_env.make_sb3_vec_env`: build one (in a ``VecMonitor``).
"""

from __future__ import annotations

from typing import Any

__all__ = ["ZTTStageSB3VecEnv", "make_sb3_vec_env"]


def __getattr__(name: str) -> Any:
    """Import the SB3 adapter lazily (it pulls in stable-baselines3 and torch)."""
    if name in __all__:
        from agents import sb3_vec_env

        return getattr(sb3_vec_env, name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
