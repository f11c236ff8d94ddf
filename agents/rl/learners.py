"""Residual learners: SAC, TD3 and PPO whose correction is exactly zero before training.

Residual policy learning (Silver et al. 2018, "Residual Policy Learning";
Johannink et al. 2019, "Residual Reinforcement Learning for Robot Control")
learns a correction on top of a working controller. What that takes here:

- **Zero at the start.** The output layer of the actor's mean is
  zero-initialised, so the deterministic action is ``tanh(0) = 0`` (SAC,
  TD3) or ``clip(0) = 0`` (PPO): the untrained agent *is* its base
  controller, bit for bit.
- **Initial-policy warm-up.** SB3's ``learning_starts`` fills the buffer with
  uniformly random actions, i.e. a residual at the full bound: here those
  first steps take the initial policy's deterministic action instead (zero,
  i.e. base transitions, or the least-squares feed-forward of
  :mod:`agents.rl.feedforward` that :func:`agents.rl.train.train` loads first), and then the
  critic alone is trained for ``critic_warmup`` gradient steps (the actor's and
  the entropy coefficient's learning rates are held at 0) before the actor moves.
- **Exploration at the scale of the need.** The initial policy std is small
  (``init_std``, a fraction of the bound), and SAC's entropy target is set
  from it, so that exploring does not cost more than the residual can gain.
- ``gradient_steps`` tied to the number of envs (``utd`` updates per env step).
- **An asymmetric actor-critic** for SAC and TD3 with ``features="reference"``
  (:mod:`agents.rl.policies`; with the default ``"all"`` both see everything).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.utils import update_learning_rate
from stable_baselines3.common.vec_env import VecEnv

from agents.config import AgentConfig
from agents.hyper import default_hyper
from agents.rl.features import actor_positions
from agents.rl.policies import AsymmetricSACPolicy, AsymmetricTD3Policy

__all__ = ["ResidualSAC", "ResidualTD3", "ALGO_CLASSES", "SB3_CLASSES", "ACTOR_SQUASH",
           "algo_name", "policy_class", "build_model", "build_for_config", "load_model",
           "actor_mean_layers", "zero_init_residual", "residual_is_zero", "set_torch_threads",
           "mask_cross_axis"]


def set_torch_threads(n: int | None = None) -> int:
    """Set torch's intra-op threads to ``n`` (default 1); return it.

    The networks here are 64 wide with batches of 256: an update takes about a
    millisecond on one core, and a second intra-op thread buys nothing. On the
    shared 2-core machine it costs a great deal: measured under load, 3 updates
    of the critic-sized net took 7-26 ms with one thread and 175-270 ms with two
    (threads spin at each op's barrier while the other core is busy). So one
    thread by default; the env's compiled step runs in the same process.
    """
    k = 1 if n is None else int(n)
    if k < 1:
        raise ValueError(f"torch threads n={n!r} must be >= 1")
    th.set_num_threads(k)
    return k


class _ZeroWarmup:
    """Mix-in for the off-policy learners: initial-policy warm-up, then critic-only updates.

    The first ``learning_starts`` steps take the initial policy's deterministic
    action (zero for the untrained agent: the base's transitions); the first
    ``critic_warmup`` updates leave the actor (and SAC's entropy coefficient)
    at learning rate 0; ``actor_learning_rate``, when set, is the actor's
    learning rate after that.
    """

    critic_warmup: int = 0
    actor_learning_rate: float | None = None

    def __init__(self, *args: Any, critic_warmup: int = 0,
                 actor_learning_rate: float | None = None, **kwargs: Any) -> None:
        self.critic_warmup = int(critic_warmup)
        self.actor_learning_rate = (None if actor_learning_rate is None
                                    else float(actor_learning_rate))
        super().__init__(*args, **kwargs)  # type: ignore[call-arg]

    def _sample_action(self, learning_starts: int, action_noise: Any = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        if self.num_timesteps < learning_starts:
            # the initial policy's own transitions (zero: the base's), not uniform actions
            a, _ = self.predict(self._last_obs, deterministic=True)  # type: ignore[attr-defined]
            a = np.asarray(a, dtype=np.float32).reshape(n_envs, *self.action_space.shape)
            return a, a.copy()
        return super()._sample_action(learning_starts, action_noise, n_envs)  # type: ignore[misc]

    def _update_learning_rate(self, optimizers: Any) -> None:
        super()._update_learning_rate(optimizers)  # type: ignore[misc]
        if self.actor_learning_rate is not None:
            update_learning_rate(self.actor.optimizer, self.actor_learning_rate)
        if self._n_updates < self.critic_warmup:
            frozen = [self.actor.optimizer]
            if getattr(self, "ent_coef_optimizer", None) is not None:
                frozen.append(self.ent_coef_optimizer)
            for opt in frozen:
                update_learning_rate(opt, 0.0)


class ResidualSAC(_ZeroWarmup, SAC):
    """SAC with the warm-up of :class:`_ZeroWarmup` (``critic_warmup`` steps)."""


class ResidualTD3(_ZeroWarmup, TD3):
    """TD3 with the warm-up of :class:`_ZeroWarmup` (``critic_warmup`` steps)."""


#: Learner classes by algorithm name.
ALGO_CLASSES: dict[str, type[BaseAlgorithm]] = {"sac": ResidualSAC, "td3": ResidualTD3,
                                                "ppo": PPO}
#: The SB3 algorithm each learner is, by name (its policies and its actor's squash).
SB3_CLASSES: dict[str, type[BaseAlgorithm]] = {"sac": SAC, "td3": TD3, "ppo": PPO}
#: The squashing function of each learner's actor: its residual is ``scale · squash(mean)``.
ACTOR_SQUASH: dict[str, str] = {"sac": "tanh", "td3": "tanh", "ppo": "clip"}


def algo_name(model: BaseAlgorithm) -> str:
    """Return the name (a key of :data:`ALGO_CLASSES`) of the algorithm ``model`` is."""
    for name, cls in SB3_CLASSES.items():
        if isinstance(model, cls):
            return name
    raise ValueError(f"unsupported model {type(model).__name__}; allowed: SAC, TD3, PPO")


def policy_class(algo: str, asymmetric: bool) -> type[BasePolicy]:
    """Return the policy class of ``algo``'s learner.

    Parameters
    ----------
    algo : {"sac", "td3", "ppo"}
    asymmetric : bool
        The actor sees part of the observation, the critic all of it
        (:mod:`agents.rl.policies`; SAC and TD3 only).

    Returns
    -------
    type
        SB3's ``MlpPolicy`` of ``algo``, or the asymmetric policy.
    """
    if not asymmetric:
        return SB3_CLASSES[algo].policy_aliases["MlpPolicy"]
    if algo == "ppo":
        raise ValueError("PPO's actor and critic share one view: actor_index must be None")
    return AsymmetricSACPolicy if algo == "sac" else AsymmetricTD3Policy


def build_model(algo: str, env: VecEnv, *, seed: int, hyper: dict[str, Any] | None = None,
                tensorboard_log: str | None = None,
                actor_index: Any = None) -> BaseAlgorithm:
    """Build a residual learner on ``env`` whose deterministic action is exactly zero.

    Parameters
    ----------
    algo : {"sac", "td3", "ppo"}
    env : VecEnv
        The (shaped) stage batch; actions in [-1, 1]³.
    seed : int
        Seed of the learner (and, through SB3, of the env).
    hyper : dict, optional
        Overrides of :func:`agents.hyper.default_hyper`.
    tensorboard_log : str, optional
        TensorBoard log directory (needs tensorboard).
    actor_index : sequence of int, optional
        SAC and TD3: the observation entries the actor sees, the critic seeing
        all (:func:`agents.rl.features.actor_positions`); None: both see all.

    Returns
    -------
    stable_baselines3.common.base_class.BaseAlgorithm
    """
    if algo not in ALGO_CLASSES:
        raise ValueError(f"unknown algorithm {algo!r}; allowed: {sorted(ALGO_CLASSES)}")
    h = {**default_hyper(algo, env.num_envs), **(hyper or {})}
    pi = [int(x) for x in h["actor_net"]]
    qf = [int(x) for x in h["critic_net"]]
    common = {"device": "cpu", "seed": int(seed), "verbose": 0,
              "tensorboard_log": tensorboard_log, "learning_rate": float(h["learning_rate"]),
              "gamma": float(h["gamma"])}
    std = float(h["init_std"])
    if algo in ("sac", "td3"):
        off = {"batch_size": int(h["batch_size"]), "buffer_size": int(h["buffer_size"]),
               "tau": float(h["tau"]), "learning_starts": int(h["learning_starts"]),
               "train_freq": 1,
               "gradient_steps": max(1, round(float(h["utd"]) * env.num_envs)),
               "critic_warmup": int(h["critic_warmup"]),
               "actor_learning_rate": h.get("actor_learning_rate")}
        kwargs: dict[str, Any] = {"net_arch": {"pi": pi, "qf": qf}}
        policy = policy_class(algo, actor_index is not None)
        if actor_index is not None:
            kwargs["actor_index"] = [int(i) for i in actor_index]
        if algo == "sac":
            # entropy target of a tanh-Gaussian of std init_std per axis (about)
            target = 3 * (math.log(std) + 0.5 * math.log(2 * math.pi * math.e))
            model = ResidualSAC(policy, env, policy_kwargs=kwargs,
                                ent_coef="auto_0.01", target_entropy=target, **off, **common)
        else:
            noise = NormalActionNoise(np.zeros(3), np.full(3, std))
            model = ResidualTD3(policy, env, policy_kwargs=kwargs,
                                action_noise=noise, **off, **common)
    else:
        model = PPO(policy_class(algo, actor_index is not None), env,
                    policy_kwargs={"net_arch": {"pi": pi, "vf": qf},
                                   "log_std_init": math.log(std)},
                    n_steps=int(h["n_steps"]), batch_size=int(h["batch_size"]),
                    n_epochs=int(h["n_epochs"]), gae_lambda=float(h["gae_lambda"]),
                    clip_range=float(h["clip_range"]), **common)
    zero_init_residual(model, std)
    if h.get("per_axis") and not pi:
        mask_cross_axis(model)
    return model


def build_for_config(cfg: AgentConfig, env: VecEnv, lay: dict[str, Any],
                     tensorboard_log: str | None = None) -> BaseAlgorithm:
    """Build the learner of an :class:`agents.config.AgentConfig` on its training env.

    The actor sees ``cfg.features``, the critic ``cfg.critic_view``
    (:func:`agents.rl.features.actor_positions`); the residual is exactly zero.
    """
    return build_model(cfg.algo, env, seed=cfg.seed, hyper=cfg.hyper,
                       tensorboard_log=tensorboard_log,
                       actor_index=actor_positions(lay, cfg.features, cfg.critic_view))


def load_model(cfg: AgentConfig, lay: dict[str, Any], path: Path, **kwargs: Any
               ) -> BaseAlgorithm:
    """Load the learner of ``cfg`` that SB3 saved in ``path`` (on the CPU).

    The policy class is the one ``cfg`` builds (:func:`policy_class`), given
    to SB3 rather than read back from the file, where it is pickled by its
    module path.

    Parameters
    ----------
    cfg : AgentConfig
    lay : dict
        The observation layout the learner was built for (:func:`agents.layout.layout`).
    path : Path
        The ``.zip`` file.
    **kwargs
        Passed to SB3's ``load`` (``env=``, ``tensorboard_log=``).

    Returns
    -------
    stable_baselines3.common.base_class.BaseAlgorithm
    """
    asymmetric = actor_positions(lay, cfg.features, cfg.critic_view) is not None
    return ALGO_CLASSES[cfg.algo].load(
        path, device="cpu", custom_objects={"policy_class": policy_class(cfg.algo, asymmetric)},
        **kwargs)


def mask_cross_axis(model: BaseAlgorithm) -> None:
    """Keep a linear actor diagonal: axis ``k``'s residual sees only axis ``k``'s features.

    Every observation feature is one of an (Z, θx, θy) triple, so feature ``j``
    belongs to axis ``j mod 3``. The training curves move the axes
    independently, so a cross-axis weight could only fit chance correlations,
    and it would act systematically on a reference whose axes move together.
    A gradient hook zeroes the cross-axis entries of the mean's (and SAC's
    log-std's) gradient; starting from zero weights, those entries stay exactly
    zero under Adam. Hooks are not saved: call again after loading to train on.
    """
    layers = actor_mean_layers(model)
    if isinstance(model, SAC):
        layers = [*layers, model.actor.log_std]
    for lin in layers:
        n_out, n_in = lin.weight.shape
        mask = th.tensor((np.arange(n_in)[None, :] % 3) == (np.arange(n_out)[:, None] % 3),
                         dtype=lin.weight.dtype)
        with th.no_grad():
            lin.weight.mul_(mask)
        lin.weight.register_hook(lambda g, m=mask: g * m)


def actor_mean_layers(model: BaseAlgorithm) -> list[th.nn.Linear]:
    """Return the output layers of the actor mean (for TD3 also of its target)."""
    if isinstance(model, SAC):
        return [model.actor.mu]
    if isinstance(model, TD3):
        return [next(m for m in reversed(model.actor.mu) if isinstance(m, th.nn.Linear)),
                next(m for m in reversed(model.actor_target.mu) if isinstance(m, th.nn.Linear))]
    if isinstance(model, PPO):
        return [model.policy.action_net]
    raise ValueError(f"unsupported model {type(model).__name__}; allowed: SAC, TD3, PPO")


def zero_init_residual(model: BaseAlgorithm, init_std: float) -> None:
    """Zero the actor mean's output layer and set the initial std to ``init_std``."""
    with th.no_grad():
        for lin in actor_mean_layers(model):
            lin.weight.zero_()
            lin.bias.zero_()
        if isinstance(model, SAC):  # state-dependent log std: constant log(init_std) at start
            model.actor.log_std.weight.zero_()
            model.actor.log_std.bias.fill_(math.log(init_std))


def residual_is_zero(model: BaseAlgorithm) -> bool:
    """Whether the actor mean's output layer is still all zeros (untrained)."""
    return all(not lin.weight.any() and not lin.bias.any() for lin in actor_mean_layers(model))
