"""SB3 ``VecEnvWrapper`` that shapes the stage task for a residual policy.

It selects the observation features the policy sees (:mod:`agents.features`)
and subtracts a penalty on the rate of the residual, ``rate_penalty ·
|a_t - a_{t-1}|²`` (actions in [-1, 1]), so that a correction that chatters at
the sensor-noise level costs reward even where it does not raise the error.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

__all__ = ["ResidualShaping"]


class ResidualShaping(VecEnvWrapper):
    """Feature selection and residual-rate penalty over a stage ``VecEnv``.

    Parameters
    ----------
    venv : VecEnv
        The stage batch (e.g. from :func:`agents.make_sb3_vec_env`).
    index : numpy.ndarray of int, shape (n_features,)
        Observation entries the policy sees.
    rate_penalty : float
        Weight of ``|a_t - a_{t-1}|²`` subtracted from the reward (>= 0).
    """

    def __init__(self, venv: VecEnv, index: np.ndarray, rate_penalty: float = 0.0) -> None:
        self.index = np.asarray(index, dtype=np.int64)
        self.rate_penalty = float(rate_penalty)
        space = spaces.Box(-np.inf, np.inf, (len(self.index),), np.float32)
        super().__init__(venv, observation_space=space)
        self._prev = np.zeros((venv.num_envs, 3))
        self._act = np.zeros((venv.num_envs, 3))

    def reset(self) -> VecEnvObs:
        """Reset all sub-envs; return the selected features (num_envs, n_features)."""
        self._prev[:] = 0.0
        return self.venv.reset()[:, self.index]

    def step_async(self, actions: np.ndarray) -> None:
        """Pass the actions on (remembered, clipped to [-1, 1], for the rate penalty)."""
        self._act = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step; penalise the residual's rate; select features (also of terminal obs)."""
        obs, reward, dones, infos = self.venv.step_wait()
        if self.rate_penalty > 0.0:
            d = self._act - self._prev
            reward = (reward - self.rate_penalty * np.sum(d * d, axis=1)).astype(np.float32)
        self._prev = self._act.copy()
        if dones.any():
            self._prev[dones] = 0.0
            for i in np.flatnonzero(dones):
                term = infos[i].get("terminal_observation")
                if term is not None:
                    infos[i]["terminal_observation"] = term[self.index]
        return obs[:, self.index], reward, dones, infos
