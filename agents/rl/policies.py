"""The actor's view of the observation: SAC and TD3 policies whose actor sees part of it.

An asymmetric actor-critic (Pinto et al. 2018, "Asymmetric Actor Critic for
Image-Based Robot Learning"): with ``features="reference"`` the actor sees
the reference features only and the critic the whole observation, tracking
error included, without which the value of a residual is a guess.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import TD3Policy

__all__ = ["SelectFeatures", "AsymmetricSACPolicy", "AsymmetricTD3Policy"]


class SelectFeatures(BaseFeaturesExtractor):
    """Features extractor that takes the observation entries ``index`` (the actor's view).

    Parameters
    ----------
    observation_space : gymnasium.spaces.Box
        The model's observation space, shape (obs_dim,).
    index : sequence of int
        Entries of the observation the actor sees.
    """

    def __init__(self, observation_space: spaces.Box, index: Any) -> None:
        idx = [int(i) for i in index]
        super().__init__(observation_space, features_dim=len(idx))
        self._index = th.as_tensor(idx, dtype=th.long)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """Return ``observations[:, index]`` (n, n_features)."""
        return observations.flatten(1)[:, self._index]


class _ActorView:
    """Policy mix-in: the actor (and its target) sees ``actor_index``; the critic everything."""

    def __init__(self, *args: Any, actor_index: Any, **kwargs: Any) -> None:
        self.actor_index = [int(i) for i in actor_index]
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: Any = None) -> Any:
        view = SelectFeatures(self.observation_space, self.actor_index)  # type: ignore[attr-defined]
        return super().make_actor(view)  # type: ignore[misc]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
        data["actor_index"] = self.actor_index
        return data


class AsymmetricSACPolicy(_ActorView, SACPolicy):
    """SAC policy whose actor sees ``actor_index`` and whose critics see the observation."""


class AsymmetricTD3Policy(_ActorView, TD3Policy):
    """TD3 policy whose actor sees ``actor_index`` and whose critics see the observation."""
