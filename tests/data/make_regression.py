"""Write ``regression.npz``: short stored runs that the regression test compares against.

Run from the repository root after a change that is *meant* to alter the
numbers (and say why in the commit)::

    python tests/data/make_regression.py

The runs: an open-loop chirp on actuator 1 (full chain), SMC-NDO and PID on a
short star (default plant, seed 0), and 20 agent steps of ``ZTTStage-v2``
(SMC-NDO base, fixed pseudo-random actions). Every 5th sample is kept.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from baselines import make_controller, simulate
from ztt_env import StageParams
from ztt_env.plant import allocation_matrix, simulate_open_loop
from ztt_env.references import chirp_signal, make_reference

OUT = Path(__file__).with_name("regression.npz")
EVERY = 5


def runs() -> dict[str, np.ndarray]:
    """Compute the stored arrays (SI units)."""
    p = StageParams()
    dv = np.zeros((3000, 3))
    dv[:, 0] = 0.5 * chirp_signal(0.3, 1.0, 250.0, p.dt)
    eff = np.linalg.solve(allocation_matrix(p), dv.T).T
    ol = simulate_open_loop(eff, p, seed=0)
    ref = make_reference("star", duration=0.2, lead_in=0.1, dwell=0.05)
    out = {"open_loop_q_meas": ol.q_meas[0, ::EVERY], "open_loop_volts": ol.volts[0, ::EVERY]}
    for name in ("smc_ndo", "pid"):
        r = simulate(ref, make_controller(name), p, seed=0)
        out[f"{name}_q_meas"] = r.q_meas[::EVERY]
        out[f"{name}_q_true"] = r.q_true[::EVERY]
        out[f"{name}_effort"] = r.effort[::EVERY]
    env = gym.make("ztt_env:ZTTStage-v2", reference=ref, base_controller="smc_ndo",
                   residual_scale=0.5, error_bound=5e-5)  # the v0 defaults the data were made with
    obs, _ = env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (20, 3)).astype(np.float32)
    o, rw = [obs], []
    for a in actions:
        obs, reward, *_ = env.step(a)
        o.append(obs)
        rw.append(reward)
    out["env_obs"] = np.array(o)
    out["env_reward"] = np.array(rw)
    return out


if __name__ == "__main__":
    np.savez_compressed(OUT, **runs())
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")
