"""Closed-loop throughput (plant + controller in one compiled loop), one core.

Prints closed-loop steps per second for one run and for a batch of 256 runs,
per controller, and for SMC-NDO with a linear residual law of eight
lookahead samples without and with its hysteresis inputs (the ratio of the
two rows is the inputs' cost; measured in the same minute); asserts nothing.
Run: ``python benchmarks/bench_closed_loop.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _timing import best_of  # noqa: E402

from baselines import LinearResidual, make_controller, simulate, simulate_batch  # noqa: E402
from ztt_env import StageParams  # noqa: E402
from ztt_env.references import make_reference  # noqa: E402


def main() -> None:
    """Measure and print closed-loop steps per second."""
    p = StageParams()
    long_ref = make_reference("spiral", duration=100.0)  # ~1 M samples
    short_ref = make_reference("spiral", duration=2.0)
    warm = make_reference("spiral", duration=0.1)
    n_batch = 256
    print("closed loop, full plant chain, one core")
    print(f"{'controller':10s} {'single (M steps/s)':>20s} {'batch 256 (M steps/s)':>23s}")
    nd = make_controller("smc_ndo")
    w = np.zeros((3, 13))
    w[:, 5:] = 0.01  # small lookahead weights: the law's cost, not its effect
    ctrls = {name: make_controller(name) for name in ("pid", "smc", "smc_ndo")}
    ctrls["+linear"] = LinearResidual(nd, w, 1.0, range(10, 90, 10))
    ctrls["+hysteresis"] = LinearResidual(nd, w, 1.0, range(10, 90, 10),
                                          hysteresis=np.full((3, 2), 0.01))
    for name, ctrl in ctrls.items():
        simulate(warm, ctrl, p)
        simulate_batch(warm, ctrl, p, seeds=np.arange(4))
        t1 = best_of(lambda ctrl=ctrl: simulate(long_ref, ctrl, p, seed=0))
        tb = best_of(lambda ctrl=ctrl: simulate_batch(short_ref, ctrl, p,
                                                    seeds=np.arange(n_batch)))
        single = long_ref.n_steps / t1
        batch = n_batch * short_ref.n_steps / tb
        print(f"{name:10s} {single / 1e6:20.2f} {batch / 1e6:23.2f}")
    print("targets: >= 3 M steps/s single (recording every sample), >= 8 M batched")


if __name__ == "__main__":
    main()
