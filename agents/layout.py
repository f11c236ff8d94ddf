"""The observation layout signature of an agent's env, and the check that two agree.

An agent that acts on the env's observation records the layout it learned
with (``agent.json``): the observation's length, whether it holds an NDO
estimate, the lookahead and the decimation. Before an agent acts, its
recorded layout is compared with the one its config builds
(:func:`config_layout`) or with the env it is given (:func:`env_layout`).
"""

from __future__ import annotations

from typing import Any

from agents.config import AgentConfig
from ztt_env.envs import ZTTStageEnv, ZTTStageVectorEnv
from ztt_env.envs.layout import obs_dim

__all__ = ["layout", "env_layout", "config_layout", "check_layout"]


def layout(has_ndo: bool, lookahead: tuple[int, int], control_decimation: int) -> dict[str, Any]:
    """Return the observation layout signature (a JSON-serialisable dict).

    Parameters
    ----------
    has_ndo : bool
        The base controller has an NDO (its estimate is observed).
    lookahead : (int, int)
        ``(n samples, spacing in agent steps)``.
    control_decimation : int
        Plant samples per agent step.

    Returns
    -------
    dict
        ``obs_dim``, ``has_ndo``, ``lookahead`` ([n, spacing]) and ``control_decimation``.
    """
    n_la = int(lookahead[0])
    return {"obs_dim": obs_dim(n_la), "has_ndo": bool(has_ndo),
            "lookahead": [n_la, int(lookahead[1])],
            "control_decimation": int(control_decimation)}


def env_layout(env: ZTTStageEnv | ZTTStageVectorEnv) -> dict[str, Any]:
    """Return the observation layout of a native env (single or vector)."""
    task = env.task
    return layout(task.has_ndo, tuple(task.cfg.lookahead), task.decim)


def config_layout(config: AgentConfig) -> dict[str, Any]:
    """Return the observation layout of the env ``config`` builds (:func:`layout`)."""
    has_ndo = config.controller().estimates_disturbance
    return layout(has_ndo, config.lookahead, config.control_decimation)


def check_layout(expected: dict[str, Any], actual: dict[str, Any]) -> None:
    """Raise a one-line ``ValueError`` if an agent's layout differs from an env's.

    Parameters
    ----------
    expected : dict
        The agent's layout (:func:`layout`).
    actual : dict
        The env's.
    """
    diff = {k: (expected.get(k), actual.get(k)) for k in set(expected) | set(actual)
            if expected.get(k) != actual.get(k)}
    if diff:
        parts = ", ".join(f"{k} {a!r} (agent) vs {b!r} (env)" for k, (a, b) in sorted(diff.items()))
        raise ValueError(f"the agent was trained with another observation layout: {parts}")
