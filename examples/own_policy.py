"""Bring your own policy: any callable ``obs -> action`` on the native vector env, against its base.

What it shows
-------------
A policy for ``ZTTStage-v2`` is anything that maps a batch of observations
``(num_envs, obs_dim)`` to actions ``(num_envs, 3)`` in [-1, 1]; the action
times ``residual_scale`` is added to the base controller's effort. Here the
policy is a proportional correction on the measured error (the first block
of the observation, :mod:`ztt_env.envs.layout`) over the paper's PID, acting
every plant sample (``control_decimation=1``; held over 10 samples it drives
episodes past ``error_bound``). The script runs it and the zero residual (the
base alone) for one episode on the same validation curves, plants and noise
seeds, and prints the true-pose RMSE of each and their ratio per axis (below
1: the policy helps). It ends with the policy on the scoreboard beside its
base (:func:`ztt.scoreboard.policy_entry`; 1.0 = the paper's
SMC-NDO). Swap ``my_policy`` for yours: a network, a table, a law, or an SB3
model (its ``predict`` is used). Run it: ``python examples/own_policy.py --quick``

``--quick``: 4 sub-envs, 0.5 s curves and a smoke scoreboard (the logo,
shortened, at ×1 on the nominal plant: seconds; numbers not comparable);
default 32 sub-envs, 2 s curves and the three test references at ×1 on the
nominal plant (minutes). The script writes no figure.
"""

import argparse

import gymnasium as gym
import numpy as np

import ztt.scoreboard as sb
from ztt_env.envs.layout import OBS_ERROR

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="4 sub-envs, 0.5 s curves")
parser.add_argument("--out", default="results/examples", help="unused: no figure")
parser.add_argument("--base", default="pid", choices=("pid", "smc", "smc_ndo"))
parser.add_argument("--gain", type=float, default=3e-3, help="action per unit of error obs")
parser.add_argument("--decimation", type=int, default=1, help="plant samples per agent step")
args = parser.parse_args()
n_envs, duration = (4, 0.5) if args.quick else (32, 2.0)


def my_policy(obs: np.ndarray) -> np.ndarray:
    """Push against the measured error (normalised by 1e-7 m, 1e-6 rad, 1e-6 rad)."""
    error = obs[:, OBS_ERROR:OBS_ERROR + 3]
    return np.clip(-args.gain * error, -1.0, 1.0).astype(np.float32)


def zero_residual(obs: np.ndarray) -> np.ndarray:
    """Return zero actions: the base controller alone."""
    return np.zeros((obs.shape[0], 3), dtype=np.float32)


def run(policy) -> np.ndarray:
    """One episode per sub-env; return the true-pose RMSE (num_envs, 3) [µm, µrad]."""
    env = gym.make_vec("ztt_env:ZTTStage-v2", num_envs=n_envs, base_controller=args.base,
                       reference_split="validation", episode_duration=duration,
                       control_decimation=args.decimation,
                       vectorization_mode="vector_entry_point")
    obs, _ = env.reset(seed=2024)  # one seed: the same curves, plants and noise for both
    rmse, done = np.full((n_envs, 3), np.nan), np.zeros(n_envs, dtype=bool)
    while not done.all():
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        for i in np.flatnonzero((terminated | truncated) & ~done):
            rmse[i] = list(info["episode_metrics"][i]["rmse_true_um_urad"].values())
            done[i] = True
    env.close()
    return rmse


base, mine = run(zero_residual), run(my_policy)
ok = ~np.isnan(mine[:, 0])  # the sub-envs whose episode reached the path proper
print(f"base {args.base}, {n_envs} validation curves of {duration} s, true-pose RMSE "
      f"(mean over the {int(ok.sum())} sub-envs that did not end early)")
print(f"{'':12s}{'Z [µm]':>10s}{'θx [µrad]':>11s}{'θy [µrad]':>11s}")
if ok.any():
    for name, v in (("base alone", base[ok]), ("my_policy", mine[ok]),
                    ("ratio", mine[ok] / base[ok])):
        print(f"{name:12s}" + "".join(f"{x:10.4f} " for x in v.mean(axis=0)))
print(f"episodes of my_policy that terminated before the path proper: {int((~ok).sum())} "
      f"of {n_envs}")

# On the scoreboard, beside its base: the test references, scored as every entry is.
mine = sb.policy_entry(my_policy, name="my_policy", base_controller=args.base,
                       env_kwargs={"control_decimation": args.decimation})  # as it trained
quick = {"references": ["logo"], "quick": True} if args.quick else {}
cfg = sb.ScoreboardConfig(entries=sb.base_entries([mine]) + [mine], speeds=[1.0],
                          nominal_only=True, **quick)
print(sb.summary_text(sb.run_scoreboard(cfg, progress=False)))
