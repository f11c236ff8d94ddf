"""Stable-Baselines3 ``VecEnv`` over the native batched stage env.

SB3 algorithms step a :class:`~stable_baselines3.common.vec_env.VecEnv`. The
usual way, ``DummyVecEnv`` of single envs, steps the plants one by one in
Python; :class:`ZTTStageSB3VecEnv` instead hands SB3 the native
:class:`~ztt_env.envs.ZTTStageVectorEnv`, which steps every plant in one
compiled call, and converts Gymnasium 1.x's next-step autoreset into SB3's
same-step reset.

Needs the ``rl`` extra (``pip install "ztt[rl]"``: stable-baselines3, torch).

Semantics of :meth:`ZTTStageSB3VecEnv.step_wait`, as ``DummyVecEnv``:

- ``dones[i] = terminated or truncated``;
- for a done sub-env the returned observation is already the first one of its
  next episode; ``infos[i]["terminal_observation"]`` is the last one of the
  finished episode and ``infos[i]["episode_metrics"]`` its metrics
  (``rmse_true_um_urad``, ``rmse_measured_um_urad``, NaN for an episode that
  ended in the lead-in, ``ended_early``, return; see
  :meth:`ztt_env.envs.task.StageTask.episode_metrics`);
- every ``infos[i]`` holds the step's ``error_true_rms_m_rad`` and
  ``error_measured_rms_m_rad`` (3,) [m, rad];
- ``infos[i]["TimeLimit.truncated"] = truncated and not terminated`` at every
  step (truncation: the end of the reference; termination: the safety bound).

Seeding follows SB3: ``seed(s)`` gives sub-env ``i`` the seed ``s + i`` at
the next :meth:`~ZTTStageSB3VecEnv.reset`, as ``DummyVecEnv`` of single envs
seeded ``s + i`` would: identical rollouts, random references included (each
sub-env draws a fresh curve from its own stream at every episode).
``set_options`` takes the native env's reset options (``reference``,
``plant_params``), used at the next reset only: one dict for all sub-envs,
or one per sub-env (merged into per-sub-env lists).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from ztt_env.envs import ZTTStageVectorEnv

__all__ = ["ZTTStageSB3VecEnv", "make_sb3_vec_env", "native_env"]


class ZTTStageSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` adapter of :class:`~ztt_env.envs.ZTTStageVectorEnv` (same-step reset).

    Parameters
    ----------
    venv : ZTTStageVectorEnv
        The native vector env; the adapter owns it from now on (do not step
        it directly).

    Attributes
    ----------
    venv : ZTTStageVectorEnv
        The wrapped native env.
    observation_space, action_space : gymnasium.spaces.Box
        The single-env spaces, as SB3 expects: observation ``(obs_dim,)``
        float32, action ``(3,)`` in [-1, 1] float32.

    Notes
    -----
    The sub-envs are rows of one native env, not separate objects:
    :meth:`get_attr` returns the native env's attribute once per index,
    :meth:`set_attr` and :meth:`env_method` act on the native env and
    therefore accept only all indices, and :meth:`env_is_wrapped` is False
    (no Gymnasium wrapper sits on a sub-env). Use SB3's ``VecMonitor`` (see
    :func:`make_sb3_vec_env`) for episode returns and lengths.
    """

    def __init__(self, venv: ZTTStageVectorEnv) -> None:
        if not isinstance(venv, ZTTStageVectorEnv):
            raise TypeError(f"venv must be a ZTTStageVectorEnv, got {type(venv).__name__}")
        self.venv = venv
        self._actions: np.ndarray | None = None
        self._needs_reset = True
        super().__init__(venv.num_envs, venv.single_observation_space,
                         venv.single_action_space)

    # ------------------------------------------------------------------ stepping
    def reset(self) -> VecEnvObs:
        """Reset every sub-env with the seeds and options set since the last reset.

        Returns
        -------
        numpy.ndarray, shape (num_envs, obs_dim), float32
            The first observations.
        """
        seeds = list(self._seeds)
        seed_arg = None if all(s is None for s in seeds) else seeds
        obs, info = self.venv.reset(seed=seed_arg, options=_merge_options(self._options))
        self.reset_infos = _split_info(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        self._needs_reset = False
        self._actions = None
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions, shape (num_envs, 3), finite, in [-1, 1] (clipped)."""
        a = np.asarray(actions)
        if a.shape != (self.num_envs, 3):
            raise ValueError(f"actions have shape {a.shape}, expected (num_envs, 3) = "
                             f"({self.num_envs}, 3)")
        self._actions = a

    def step_wait(self) -> VecEnvStepReturn:
        """Step every sub-env and reset the finished ones in the same step.

        Returns
        -------
        obs : numpy.ndarray, shape (num_envs, obs_dim), float32
            Observations; the first of the next episode for done sub-envs.
        rewards : numpy.ndarray, shape (num_envs,), float32
        dones : numpy.ndarray, shape (num_envs,), bool
            ``terminated or truncated``.
        infos : list of dict, length num_envs
            ``"TimeLimit.truncated"`` always; ``"terminal_observation"`` and
            ``"episode_metrics"`` for done sub-envs.

        Raises
        ------
        RuntimeError
            Before the first :meth:`reset` or without :meth:`step_async`.
        ValueError
            On non-finite actions (from the native env).
        """
        if self._needs_reset:
            raise RuntimeError("call reset() before stepping the env")
        if self._actions is None:
            raise RuntimeError("call step_async(actions) before step_wait()")
        actions, self._actions = self._actions, None
        obs, reward, term, trunc, info = self.venv.step(actions)
        dones = term | trunc
        infos = _split_info(info, self.num_envs)
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = obs[i].copy()
                self.reset_infos[i] = {}
            obs = self.venv.reset_members(dones)
        return obs, reward.astype(np.float32), dones.copy(), infos

    def close(self) -> None:
        """Close the native env."""
        self.venv.close()

    # --------------------------------------------------------- attribute access
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Return the native env's attribute ``attr_name`` once per requested index."""
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` on the native env (shared by all sub-envs: all indices only)."""
        self._require_all(indices, "set_attr")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call the native env's method once; its result is returned for each sub-env."""
        self._require_all(indices, "env_method")
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in range(self.num_envs)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        """Return False per index: no Gymnasium wrapper sits on a native sub-env."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Return None per sub-env: the native env does not render."""
        warnings.warn("ZTTStageVectorEnv does not render; use ZTTStageEnv(render_mode="
                      "'rgb_array') for images", stacklevel=2)
        return [None for _ in range(self.num_envs)]

    def _require_all(self, indices: VecEnvIndices, what: str) -> None:
        idx = sorted(set(self._get_indices(indices)))
        if idx != list(range(self.num_envs)):
            raise ValueError(f"{what}: the {self.num_envs} sub-envs share one native "
                             f"ZTTStageVectorEnv, so indices must be all of them, got {idx}")


def _merge_options(opts: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Turn SB3's per-env options into the native env's one dict.

    Dicts holding the same objects pass as one; different ones become, per
    key, a list with one value per sub-env (``None`` where a sub-env's dict
    lacks the key: that sub-env keeps the configured value).
    """
    if not any(opts):
        return None
    first = opts[0]
    if all(o.keys() == first.keys() and all(o[k] is first[k] for k in o) for o in opts):
        return dict(first)
    keys = sorted({k for o in opts for k in o})
    return {k: [o.get(k) for o in opts] for k in keys}


def _split_info(info: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Turn a native vector info dict into SB3's list of per-env dicts.

    Gymnasium's vector format: a value per env with a ``"_key"`` mask (the
    native env's layout); an entry masked out or ``None`` is left out, and a
    value that is not a sequence of length ``n`` goes to every env.
    """
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get(f"_{key}")
        per_env = isinstance(value, (list, tuple, np.ndarray)) and len(value) == n
        for i in range(n):
            if mask is not None and not mask[i]:
                continue
            v = value[i] if per_env else value
            if v is not None:
                out[i][key] = v
    return out


def make_sb3_vec_env(num_envs: int = 8, *, seed: int | None = None, monitor: bool = True,
                     **env_kwargs: Any) -> VecEnv:
    """Build the native stage batch as an SB3 ``VecEnv``.

    Parameters
    ----------
    num_envs : int, optional
        Number of plants stepped together, default 8.
    seed : int, optional
        Sub-env ``i`` is seeded ``seed + i`` at the first reset (SB3's
        ``VecEnv.seed``). An algorithm built with ``seed=`` reseeds it the
        same way.
    monitor : bool, optional
        Wrap in SB3's ``VecMonitor`` (default True) so that episode returns
        and lengths reach ``infos[i]["episode"]`` and the training logs.
    **env_kwargs
        The arguments of :class:`~ztt_env.envs.ZTTStageEnv` (``reference``,
        ``base_controller``, ``control_decimation``, ...).

    Returns
    -------
    stable_baselines3.common.vec_env.VecEnv
        :class:`ZTTStageSB3VecEnv`, in a ``VecMonitor`` if ``monitor``.
    """
    venv: VecEnv = ZTTStageSB3VecEnv(ZTTStageVectorEnv(num_envs, **env_kwargs))
    if seed is not None:
        venv.seed(int(seed))
    if monitor:
        venv = VecMonitor(venv)
    return venv


def native_env(venv: VecEnv) -> ZTTStageVectorEnv:
    """Return the native vector env under SB3 wrappers and the adapter.

    Parameters
    ----------
    venv : VecEnv
        :class:`ZTTStageSB3VecEnv`, or a stack of ``VecEnvWrapper`` over one
        (``VecMonitor``, :class:`agents.rl.shaping.ResidualShaping`, ...).

    Returns
    -------
    ZTTStageVectorEnv

    Raises
    ------
    TypeError
        If no :class:`ZTTStageSB3VecEnv` sits under ``venv``.
    """
    env: Any = venv
    while not isinstance(env, ZTTStageSB3VecEnv):
        if not hasattr(env, "venv"):
            raise TypeError(f"no ZTTStageSB3VecEnv under {type(venv).__name__}")
        env = env.venv
    return env.venv
