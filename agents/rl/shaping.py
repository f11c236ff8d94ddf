"""SB3 ``VecEnvWrapper`` that shapes the stage task for a residual policy.

It selects the observation features the model sees (:mod:`agents.rl.features`),
optionally pays the reward *relative to the base controller* (the env's reward
minus the reward the base alone earns on the same curve, plant and sensor
noise), and subtracts a penalty on the rate of the residual, ``rate_penalty ·
|a_t - a_{t-1}|²`` (actions in [-1, 1]), so that a correction that chatters at
the sensor-noise level costs reward even where it does not raise the error.

The relative reward removes from every step what no action changes: the
tracking error the base makes on that curve, most of it the sensor noise it
feeds back. The base's reward depends only on the episode's curve, plant and
noise (not on the policy), so over episodes that run to their end subtracting
it leaves the best policy the same and only takes that error out of the
critic's targets; an episode that ends early (the safety bound) loses the
remaining steps' (negative) base reward with them, which shifts the
incentive near the bound. The base's run is
``baselines.simulate`` of the member's episode (the very arithmetic of the
env's step with a zero residual), computed once per episode.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from baselines import simulate
from ztt_env.envs import ZTTStageVectorEnv
from ztt_env.loop.features import ERROR_SCALE

__all__ = ["ResidualShaping", "base_step_rewards"]


def base_step_rewards(native: ZTTStageVectorEnv, i: int) -> np.ndarray:
    """Return the reward per agent step the base alone earns in member ``i``'s episode.

    Parameters
    ----------
    native : ztt_env.envs.ZTTStageVectorEnv
        The native env (just reset for member ``i``).
    i : int
        Member.

    Returns
    -------
    numpy.ndarray, shape (n_agent_steps,)
        ``-Σ_k w_k · mean over the step's plant samples of (e_k / ERROR_SCALE_k)²``
        with ``e`` the base's tracking error (true pose, or measured with
        ``reward_pose="measured"``): the env's reward without the action
        penalty; 0 after the base's run diverged.
    """
    task = native.task
    ref = task.reference(i)
    res = simulate(ref, task.controller, task.member_params[i], seed=int(task.noise_seed[i]))
    q = res.q_true if task.cfg.reward_pose == "true" else res.q_meas
    e2 = ((q - ref.pos) / ERROR_SCALE) ** 2 @ np.asarray(task.weights, dtype=float)
    if res.diverged:  # the arrays are zero from where the run stopped
        moving = np.flatnonzero(np.any(res.q_true != 0.0, axis=1))
        e2[(moving[-1] + 1 if len(moving) else 0):] = 0.0
    dec = int(task.decim)
    n_steps = -(-len(e2) // dec)
    pad = np.full(n_steps * dec, np.nan)
    pad[:len(e2)] = e2
    return -np.nanmean(pad.reshape(n_steps, dec), axis=1)


class ResidualShaping(VecEnvWrapper):
    """Feature selection, base-relative reward and residual-rate penalty over a stage ``VecEnv``.

    Parameters
    ----------
    venv : VecEnv
        The stage batch (e.g. from :func:`agents.rl.vec_env.make_sb3_vec_env`).
    index : numpy.ndarray of int, shape (n_features,)
        Observation entries the model sees.
    rate_penalty : float
        Weight of ``|a_t - a_{t-1}|²`` subtracted from the reward (>= 0).
    native : ztt_env.envs.ZTTStageVectorEnv, optional
        The native env under ``venv``: when given, the reward is relative to
        the base controller's on the same episode (:func:`base_step_rewards`).
    """

    def __init__(self, venv: VecEnv, index: np.ndarray, rate_penalty: float = 0.0,
                 native: ZTTStageVectorEnv | None = None) -> None:
        self.index = np.asarray(index, dtype=np.int64)
        self.rate_penalty = float(rate_penalty)
        space = spaces.Box(-np.inf, np.inf, (len(self.index),), np.float32)
        super().__init__(venv, observation_space=space)
        self._prev = np.zeros((venv.num_envs, 3))
        self._act = np.zeros((venv.num_envs, 3))
        self.native = native
        self._base: list[np.ndarray] = []
        self._t = np.zeros(venv.num_envs, dtype=np.int64)

    def _start(self, i: int) -> None:
        self._base[i] = base_step_rewards(self.native, i)
        self._t[i] = 0

    def reset(self) -> VecEnvObs:
        """Reset all sub-envs; return the selected features (num_envs, n_features)."""
        self._prev[:] = 0.0
        obs = self.venv.reset()
        if self.native is not None:
            self._base = [np.zeros(0)] * self.num_envs
            for i in range(self.num_envs):
                self._start(i)
        return obs[:, self.index]

    def step_async(self, actions: np.ndarray) -> None:
        """Pass the actions on (remembered, clipped to [-1, 1], for the rate penalty)."""
        self._act = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step; subtract the base's reward and the rate penalty; select features."""
        obs, reward, dones, infos = self.venv.step_wait()
        reward = np.asarray(reward, dtype=np.float64)
        if self.native is not None:
            for i in range(self.num_envs):
                b = self._base[i]
                reward[i] -= b[self._t[i]] if self._t[i] < len(b) else 0.0
            self._t += 1
        if self.rate_penalty > 0.0:
            d = self._act - self._prev
            reward = reward - self.rate_penalty * np.sum(d * d, axis=1)
        self._prev = self._act.copy()
        if dones.any():
            self._prev[dones] = 0.0
            for i in np.flatnonzero(dones):
                term = infos[i].get("terminal_observation")
                if term is not None:
                    infos[i]["terminal_observation"] = term[self.index]
                if self.native is not None:
                    self._start(int(i))
        return obs[:, self.index], reward.astype(np.float32), dones, infos
