"""An SB3 residual agent, and on disk: ``model.zip`` (SB3) beside ``agent.json`` (its config).

``agent.json`` holds the :class:`~agents.config.AgentConfig`, the resolved env
settings the policy learned with (residual scale, reward weights), the
observation layout, and the training record (validation curve, wall time,
a check RMSE). :func:`load_sb3_agent` refuses an agent whose layout does not
match the env its config builds (one-line ``ValueError``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from agents.config import AgentConfig
from agents.json_files import write_json
from agents.layout import check_layout, config_layout
from agents.rl.features import feature_index, model_features
from agents.rl.learners import load_model, set_torch_threads
from baselines import Controller
from ztt_env.params import DEFAULT_DT

__all__ = ["ResidualAgent", "save_agent", "load_sb3_agent", "agent_document", "AGENT_FILE",
           "MODEL_FILE"]

#: The agent's config, env settings, layout and training record.
AGENT_FILE = "agent.json"
#: The SB3 learner.
MODEL_FILE = "model.zip"


@dataclass
class ResidualAgent:
    """A residual policy with what it needs to act on the stage env.

    Attributes
    ----------
    model : stable_baselines3.common.base_class.BaseAlgorithm
        The SB3 learner (its policy acts).
    config : AgentConfig
    env_settings : dict
        ``residual_scale`` (3,) [effort units], ``reward_weights`` (3,) and
        the other env keyword arguments the agent was trained with.
    layout : dict
        Observation layout (:func:`agents.layout.layout`).
    record : dict
        Training record (validation history, wall time, check RMSE, ...).
    """

    model: BaseAlgorithm
    config: AgentConfig
    env_settings: dict[str, Any]
    layout: dict[str, Any]
    record: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        cfg = self.config
        self.index = feature_index(self.layout, model_features(cfg.features, cfg.critic_view))
        n_model = int(np.prod(self.model.observation_space.shape))
        if n_model != len(self.index):
            raise ValueError(f"the agent was trained with another observation layout: the "
                             f"model takes {n_model} features, its config gives "
                             f"{len(self.index)}")

    @property
    def name(self) -> str:
        """A short label, e.g. ``"smc_ndo+sac"`` (``"smc_ndo+linear+sac"`` over a law)."""
        law = "+linear" if self.config.base_law is not None else ""
        return f"{self.config.base}{law}+{self.config.algo}"

    @property
    def residual_scale(self) -> tuple[float, float, float]:
        """Effort of a full action per axis [effort units]."""
        return tuple(float(x) for x in self.env_settings["residual_scale"])  # type: ignore

    def controller(self, dt: float = DEFAULT_DT) -> Controller:
        """Return the base :class:`baselines.Controller`."""
        return self.config.controller(dt)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions for env observations.

        Parameters
        ----------
        obs : numpy.ndarray, shape (n, obs_dim), float32
            Full env observations (this agent's layout).

        Returns
        -------
        numpy.ndarray, shape (n, 3), float64
            Actions in [-1, 1].
        """
        o = np.asarray(obs, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != self.layout["obs_dim"]:
            raise ValueError(f"observations have shape {o.shape}; this agent takes (n, "
                             f"{self.layout['obs_dim']})")
        # SB3's ``policy.predict(obs, deterministic=True)`` step by step, the same arithmetic
        # (tested bit for bit), without the per-call eval-mode switch and input checks that
        # cost most of a step with the agent at the plant's 10 kHz
        pol = self.model.policy
        if pol.training:
            pol.set_training_mode(False)
        with th.no_grad():
            a = pol._predict(th.as_tensor(np.ascontiguousarray(o[:, self.index]),
                                          device=pol.device), deterministic=True)
        a = a.cpu().numpy().reshape((-1, *pol.action_space.shape))
        if pol.squash_output:
            a = pol.unscale_action(a)
        else:
            a = np.clip(a, pol.action_space.low, pol.action_space.high)
        return np.asarray(a, dtype=np.float64)

    def check_env_layout(self, env_layout: dict[str, Any]) -> None:
        """Raise a one-line ``ValueError`` if ``env_layout`` is not this agent's."""
        check_layout(self.layout, env_layout)


def agent_document(config: AgentConfig, env_settings: dict[str, Any], lay: dict[str, Any],
                   record: dict[str, Any]) -> dict[str, Any]:
    """Return the content of ``agent.json``."""
    return {"format": "ztt-residual-agent/1", "config": config.to_dict(),
            "env_settings": env_settings, "layout": lay, "record": record}


def save_agent(directory: str | Path, model: BaseAlgorithm, config: AgentConfig,
               env_settings: dict[str, Any], lay: dict[str, Any],
               record: dict[str, Any] | None = None) -> Path:
    """Write ``model.zip`` and ``agent.json`` into ``directory``; return it."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / "model.tmp.zip"
    model.save(tmp)
    os.replace(tmp, d / MODEL_FILE)
    doc = agent_document(config, env_settings, lay, record or {})
    write_json(d / AGENT_FILE, doc)
    return d


def load_sb3_agent(directory: Path, label: str | None = None) -> ResidualAgent:
    """Load the SB3 agent in ``directory`` (``agent.json`` and ``model.zip``).

    Parameters
    ----------
    directory : Path
        The agent's directory.
    label : str, optional
        How the user named it, for messages (default ``directory``).

    Returns
    -------
    ResidualAgent

    Raises
    ------
    ValueError
        A missing file, an unreadable ``agent.json``, or an observation layout
        that does not match the one its config builds.
    """
    d = Path(directory)
    name = str(d) if label is None else label
    for file in (AGENT_FILE, MODEL_FILE):
        if not (d / file).is_file():
            raise ValueError(f"agent {name!r}: missing {file} in {str(d)!r}")
    try:
        doc = json.loads((d / AGENT_FILE).read_text())
        config = AgentConfig.from_dict(doc["config"])
        env_settings, lay, record = doc["env_settings"], doc["layout"], doc.get("record", {})
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"agent {name!r}: unreadable {AGENT_FILE} ({exc!r})") from None
    check_layout(lay, config_layout(config))
    set_torch_threads()
    return ResidualAgent(load_model(config, lay, d / MODEL_FILE), config, env_settings, lay,
                         record)
