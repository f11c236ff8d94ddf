"""Make the Gymnasium env and roll out one episode with a zero and a random residual.

What it shows
-------------
``gym.make("ztt_env:ZTTStage-v2")`` builds the residual-control task: the
paper's SMC-NDO tracks a reference at 10 kHz and the agent adds a bounded
correction every ``control_decimation`` samples (default 10). The script
prints the spaces, runs one episode with a zero action (the base alone) and
two with uniform random actions (10 % of full scale, and full scale) on the
same curve, plant and noise seed, and prints the ``info["episode_metrics"]``
of each: the true- and measured-pose RMSE over the path proper (µm / µrad),
the return and how the episode ended. A zero residual is the base controller
exactly; a small random one makes the tracking worse; a full-scale random one
drives the error past ``error_bound`` and terminates the episode, in the
lead-in (``ended_early``: no sample of the path proper, so the RMSEs are NaN).

Run it::

    python examples/env_rollout.py --quick

``--quick`` uses 0.5 s of path per episode instead of the default 2 s. The
script writes no figure.
"""

import argparse

import gymnasium as gym
import numpy as np

import ztt_env  # noqa: F401  (registers ZTTStage-v2; gym.make("ztt_env:...") does it too)

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="0.5 s of path (default 2 s)")
parser.add_argument("--out", default="results/examples", help="unused: no figure")
parser.add_argument("--base", default="smc_ndo", help="pid, smc, smc_ndo or none")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()

env = gym.make("ztt_env:ZTTStage-v2", base_controller=args.base,
               episode_duration=0.5 if args.quick else 2.0)
print("action space     ", env.action_space)
print("observation space", env.observation_space)
print("residual_scale   ", env.unwrapped.config.residual_scale, "[effort units per unit action]")

rng = np.random.default_rng(args.seed)
policies = {
    "zero": lambda obs: np.zeros(3, dtype=np.float32),
    "random, 10 % of full scale": lambda obs: rng.uniform(-0.1, 0.1, 3).astype(np.float32),
    "random, full scale": lambda obs: rng.uniform(-1.0, 1.0, 3).astype(np.float32),
}
for name, policy in policies.items():
    obs, info = env.reset(seed=args.seed)  # one seed: the same curve, plant and noise
    steps, done = 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        steps += 1
        done = terminated or truncated
    m = info["episode_metrics"]
    true, meas = m["rmse_true_um_urad"], m["rmse_measured_um_urad"]
    print(f"\n{name} residual: {steps} agent steps, return {m['return']:.1f}, terminated "
          f"{m['terminated']}, ended_early {m['ended_early']}, path_fraction "
          f"{m['path_fraction']:.2f}")
    for pose, r in (("true", true), ("measured", meas)):
        print(f"  {pose:8s} RMSE  Z {r['Z']:.4f} um, θx {r['theta_x']:.3f} urad, "
              f"θy {r['theta_y']:.3f} urad")
env.close()
