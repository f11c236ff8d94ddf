"""The features a residual policy sees: which entries of the env's observation, by view.

The env's observation (:mod:`ztt_env.envs.layout`) is, per agent step,
``[error (3), velocity (3), base effort (3), NDO estimate (3, 0 without an
NDO), lookahead (3 n), previous action (3)]``, already normalised by physical
scales. A policy sees either all of it (``"all"``) or only the reference
lookahead and its previous action (``"reference"``): a feed-forward residual
that depends on the reference alone and so cannot feed sensor noise back.
The critic of SAC and TD3 sees all of it by default (an asymmetric
actor-critic: the value of an action depends on the tracking error the actor
does not see), so the model takes the union of the two views and the actor
selects its own (:func:`actor_positions`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.config import FEATURES
from ztt_env.envs.layout import OBS_LOOKAHEAD

__all__ = ["feature_index", "model_features", "actor_positions"]


def feature_index(lay: dict[str, Any], features: str) -> np.ndarray:
    """Return the indices of the env observation a policy with ``features`` sees.

    Parameters
    ----------
    lay : dict
        The env's observation layout (:func:`agents.layout.layout`).
    features : {"all", "reference"}

    Returns
    -------
    numpy.ndarray of int64, shape (n_features,)
    """
    dim = int(lay["obs_dim"])
    if features == "all":
        return np.arange(dim, dtype=np.int64)
    if features == "reference":
        return np.arange(OBS_LOOKAHEAD, dim, dtype=np.int64)  # lookahead and previous action
    raise ValueError(f"features={features!r}; allowed: {list(FEATURES)}")


def model_features(features: str, critic_features: str) -> str:
    """Return what the SB3 model takes: the union of the actor's and the critic's views."""
    for name, v in (("features", features), ("critic_features", critic_features)):
        if v not in FEATURES:
            raise ValueError(f"{name}={v!r}; allowed: {list(FEATURES)}")
    return "all" if "all" in (features, critic_features) else "reference"


def actor_positions(lay: dict[str, Any], features: str,
                    critic_features: str) -> np.ndarray | None:
    """Positions of the actor's features in the model's observation.

    Returns
    -------
    numpy.ndarray of int64 or None
        None when the actor sees the whole model observation (symmetric views).
    """
    if model_features(features, critic_features) == features:
        return None
    return feature_index(lay, features)  # the model takes the full observation
