"""Training speed of the residual learners: native vector env vs SB3's DummyVecEnv.

For SAC and PPO (the agents' defaults, zero-initialised residual), trains on
``n_envs`` plants of the default task, once on the native batch through
:func:`agents.make_sb3_vec_env` and once on ``DummyVecEnv`` of as many
``ZTTStageEnv`` (same env arguments, same shaping wrapper), in the same run,
and prints env steps/s and gradient steps/s while learning (after SAC's
zero-residual warm-up, which is timed apart).

Usage::

    python benchmarks/bench_train.py [n_envs] [steps]
"""

from __future__ import annotations

import sys
import time

from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from agents.config import AgentConfig
from agents.env_settings import env_kwargs, resolve_settings
from agents.layout import env_layout
from agents.rl.features import feature_index, model_features
from agents.rl.learners import build_for_config, set_torch_threads
from agents.rl.shaping import ResidualShaping
from agents.rl.training_env import make_training_env
from ztt_env.envs import ZTTStageEnv


def _dummy(cfg: AgentConfig, settings: dict) -> ResidualShaping:
    kw = env_kwargs(cfg, settings)
    envs = [(lambda i=i: ZTTStageEnv(**kw)) for i in range(cfg.n_envs)]
    venv = VecMonitor(DummyVecEnv(envs))
    venv.seed(cfg.seed)
    probe = ZTTStageEnv(**kw)
    view = model_features(cfg.features, cfg.critic_view)
    return ResidualShaping(venv, feature_index(env_layout(probe), view), cfg.rate_penalty)


def _grad_steps(model) -> int:
    if model.__class__.__name__ == "PPO":
        per_epoch = (model.n_steps * model.n_envs) // model.batch_size
        return int(model._n_updates) * per_epoch
    return int(model._n_updates)


def main() -> None:
    n_envs = int(sys.argv[1]) if len(sys.argv) > 1 else 16
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 16_384
    threads = set_torch_threads()
    print(f"n_envs={n_envs}, {steps} timed env steps per run, torch threads {threads}")
    print(f"{'algo':5s} {'env':8s} {'warm-up steps/s':>16s} {'env steps/s':>12s} "
          f"{'grad steps/s':>13s}")
    for algo in ("sac", "ppo"):
        # the relative reward needs the native env, and the single env takes one set of
        # curve options: both envs run without the one and with the default curves
        cfg = AgentConfig(algo=algo, n_envs=n_envs, reward_weights=(1.0, 1.0, 1.0),
                          relative_reward=False, curves="single")
        settings = resolve_settings(cfg)
        lay = env_layout(ZTTStageEnv(**env_kwargs(cfg, settings)))
        for kind in ("native", "dummy"):
            env = make_training_env(cfg, settings) if kind == "native" else _dummy(cfg, settings)
            hyper = {"learning_starts": 2048} if algo == "sac" else {}
            model = build_for_config(cfg.replace(hyper=hyper), env, lay)
            warm = ""
            if algo == "sac":
                t = time.perf_counter()
                model.learn(2048)
                warm = f"{2048 / (time.perf_counter() - t):16.0f}"
            g0 = _grad_steps(model)
            t = time.perf_counter()
            model.learn(steps, reset_num_timesteps=algo != "sac")
            wall = time.perf_counter() - t
            g = _grad_steps(model) - g0
            print(f"{algo:5s} {kind:8s} {warm:>16s} {steps / wall:12.0f} {g / wall:13.0f}",
                  flush=True)
            env.close()


if __name__ == "__main__":
    main()
