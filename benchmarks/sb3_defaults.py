"""A user's plain SB3 run on the env: does it wreck the loop?

Trains SB3's PPO and SAC with every hyperparameter at SB3's default on
``agents.make_sb3_vec_env(16, base_controller="smc_ndo", episode_duration=0.3)``
(the env's own defaults otherwise: ``residual_scale``, ``error_bound``,
``control_decimation``), counts the episodes that end early (the env's
``error_bound``) and those that run to their end during training, then runs
the trained policy (deterministic) and the zero residual (the base alone)
on the same 16 validation curves, plants and noise seeds and prints the
ratio of their true-pose RMSE per axis. Writes ``results/sb3_defaults.json``.

Run: ``python benchmarks/sb3_defaults.py [STEPS] [ALGO ...]`` (default
100 000 steps, ``ppo sac``; about 30 min per algorithm on one core). Asserts
nothing.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback

from agents import make_sb3_vec_env

OUT = Path("results") / "sb3_defaults.json"
N_ENVS = 16
ENV_KW = {"base_controller": "smc_ndo", "episode_duration": 0.3}


class EpisodeEnds(BaseCallback):
    """Count episodes that end at the time limit and those that end early."""

    def __init__(self) -> None:
        super().__init__()
        self.early = 0
        self.complete = 0

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                m = info.get("episode_metrics", {})
                if m.get("ended_early", False):
                    self.early += 1
                else:
                    self.complete += 1
        return True


def rollout(policy, seed: int) -> np.ndarray:
    """One validation episode per sub-env; return the true-pose RMSE (N_ENVS, 3) [µm, µrad]."""
    venv = make_sb3_vec_env(N_ENVS, seed=seed, reference_split="validation", **ENV_KW)
    obs = venv.reset()
    rmse = np.full((N_ENVS, 3), np.nan)
    done = np.zeros(N_ENVS, dtype=bool)
    while not done.all():
        obs, _, dones, infos = venv.step(policy(obs))
        for i in np.flatnonzero(dones & ~done):
            rmse[i] = list(infos[i]["episode_metrics"]["rmse_true_um_urad"].values())
            done[i] = True
    venv.close()
    return rmse


def main() -> None:
    """Train each algorithm with SB3's defaults, validate, print and write."""
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    algos = sys.argv[2:] or ["ppo", "sac"]
    torch.set_num_threads(1)
    print(f"SB3 defaults on make_sb3_vec_env({N_ENVS}, {ENV_KW}): {', '.join(algos)}, "
          f"{steps} steps each (about {steps / 3500:.0f} min each on one core)", flush=True)
    base = rollout(lambda o: np.zeros((len(o), 3), np.float32), seed=12345)
    out: dict = {"steps": steps, "n_envs": N_ENVS, "env": ENV_KW, "runs": {}}
    for name in algos:
        cls = {"ppo": PPO, "sac": SAC}[name]
        t0 = time.perf_counter()
        model = cls("MlpPolicy", make_sb3_vec_env(N_ENVS, seed=0, **ENV_KW), device="cpu",
                    seed=0)
        cb = EpisodeEnds()
        model.learn(steps, callback=cb)
        wall = time.perf_counter() - t0
        got = rollout(lambda o, m=model: m.predict(o, deterministic=True)[0], seed=12345)
        ok = ~np.isnan(got[:, 0])
        ratio = (got[ok] / base[ok]).mean(axis=0) if ok.any() else np.full(3, np.nan)
        out["runs"][name] = {"ended_early": cb.early, "complete": cb.complete,
                             "wall_s": wall, "validation_ended_early": int((~ok).sum()),
                             "ratio_true": ratio.tolist()}
        print(f"{name}: {steps} steps in {wall:.0f} s; training episodes ended early "
              f"{cb.early}, complete {cb.complete}; validation: {int((~ok).sum())}/{N_ENVS} "
              f"ended early, true-pose RMSE / base (Z, θx, θy) "
              f"{np.round(ratio, 3).tolist()}", flush=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
