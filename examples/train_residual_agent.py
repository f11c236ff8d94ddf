"""Train a PPO residual on top of SMC-NDO for a few thousand steps and compare it with the base.

What it shows
-------------
:func:`agents.make_sb3_vec_env` wraps the native batched env as a
stable-baselines3 ``VecEnv``; any SB3 algorithm trains on it. The script
trains PPO on random training curves with its output layer zeroed (the
residual starts as the base alone), a small learning rate and little
exploration noise (SB3's defaults, 3e-4 and unit noise, soon drive the stage
past ``error_bound``). It then runs the deterministic policy and the zero
residual on the same validation curves, plants and noise seeds and prints
the true-pose RMSE per sub-env and the ratio agent / base per axis (below 1:
the agent helps). Plain PPO does not beat the base here: near 1 after 4096
steps, θx about 8 % worse after the default 50 000 (this script's output).
``ztt train`` (docs/agents.md) is the full pipeline: a fitted linear start,
checkpoints chosen on validation, and ``ztt eval --agent DIR`` on the test
references. The model is saved as ``ppo_residual.zip`` in ``--out``.

Run it::

    python examples/train_residual_agent.py --quick

``--quick``: 4096 steps on 0.5 s curves; default 50 000 steps on 2 s curves.
"""

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO

from agents import make_sb3_vec_env

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="4096 steps, 0.5 s curves")
parser.add_argument("--out", default="results/examples", help="directory of the model")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
torch.set_num_threads(1)
steps, duration, n_envs = (4096, 0.5, 4) if args.quick else (50_000, 2.0, 8)
env_kwargs = {"base_controller": "smc_ndo", "episode_duration": duration}

# 1. Train on the training split (a fresh random curve every episode).
venv = make_sb3_vec_env(n_envs, seed=0, **env_kwargs)
model = PPO("MlpPolicy", venv, n_steps=256, batch_size=256, learning_rate=1e-5, seed=0,
            policy_kwargs={"log_std_init": -2.0}, device="cpu", verbose=0)
with torch.no_grad():  # the mean action's layer at zero: the residual starts at exactly 0
    model.policy.action_net.weight.zero_()
    model.policy.action_net.bias.zero_()
model.learn(total_timesteps=steps)
model.save(out / "ppo_residual")
print(f"trained PPO for {model.num_timesteps} steps; saved {out / 'ppo_residual.zip'}")


# 2. One episode per sub-env on validation curves: the agent, then the base alone.
def episode_rmse(policy):
    """Run one episode of every sub-env; return the true-pose RMSE (n_envs, 3) [µm, µrad].

    A sub-env that terminated before the path proper began has NaN RMSEs.
    """
    env = gym.make_vec("ztt_env:ZTTStage-v2", num_envs=n_envs, reference_split="validation",
                       vectorization_mode="vector_entry_point", **env_kwargs)
    obs, _ = env.reset(seed=12345)  # the same seed: the same curves, plants and noise
    rmse, done = np.full((n_envs, 3), np.nan), np.zeros(n_envs, dtype=bool)
    while not done.all():
        obs, _, _, _, info = env.step(policy(obs))
        for i in np.flatnonzero(info.get("_episode_metrics", np.zeros(n_envs, bool)) & ~done):
            rmse[i] = list(info["episode_metrics"][i]["rmse_true_um_urad"].values())
            done[i] = True
    return rmse


agent = episode_rmse(lambda obs: model.predict(obs, deterministic=True)[0])
base = episode_rmse(lambda obs: np.zeros((n_envs, 3), dtype=np.float32))
print(f"{'sub-env':8s} {'base Z, θx, θy [um, urad]':>28s} {'agent / base':>24s}")
for i in range(n_envs):
    print(f"{i:<8d} {base[i, 0]:8.4f} {base[i, 1]:9.3f} {base[i, 2]:9.3f}   "
          + " ".join(f"{x:7.3f}" for x in agent[i] / base[i]))
print("mean ratio per axis (Z, θx, θy):", np.round((agent / base).mean(axis=0), 3))
