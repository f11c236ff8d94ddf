"""Closed-loop throughput (plant + controller in one compiled loop), one core.

Prints closed-loop steps per second for one run and for a batch of 256 runs,
per controller, beside the open-loop plant batch of the same run (each rate
also as a ratio to it, so two trees or two machines compare by ratio); then
SMC-NDO with a linear residual law of eight lookahead samples without and
with its hysteresis inputs, and the user law of docs/extending.md (a PI with
a notch) with its ratio to the built-in SMC-NDO. Asserts nothing.
Run: ``python benchmarks/bench_closed_loop.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _doc_law import doc_law_module  # noqa: E402
from _timing import best_of  # noqa: E402

from baselines import LinearResidual, make_controller, simulate, simulate_batch  # noqa: E402
from ztt_env import StageParams  # noqa: E402
from ztt_env.plant import Plant  # noqa: E402
from ztt_env.references import make_reference  # noqa: E402

N_BATCH = 256


def _plant_batch(p: StageParams, n_steps: int) -> float:
    """Return the open-loop plant batch's rate [plant-steps/s] (no recording)."""
    u = np.random.default_rng(0).normal(0.0, 5.0, size=(N_BATCH, n_steps, 3))
    plant = Plant(p, n_envs=N_BATCH, seed=0)
    plant.advance(u[:, :10])

    def run() -> None:
        plant.reset(0)
        plant.advance(u)

    return N_BATCH * n_steps / best_of(run)


def main() -> None:
    """Measure and print closed-loop steps per second and the ratios."""
    p = StageParams()
    long_ref = make_reference("spiral", duration=100.0)  # ~1 M samples
    short_ref = make_reference("spiral", duration=2.0)
    warm = make_reference("spiral", duration=0.1)
    nd = make_controller("smc_ndo")
    w = np.zeros((3, 13))
    w[:, 5:] = 0.01  # small lookahead weights: the law's cost, not its effect
    ctrls = {name: make_controller(name) for name in ("pid", "smc", "smc_ndo")}
    ctrls["+linear"] = LinearResidual(nd, w, 1.0, range(10, 90, 10))
    ctrls["+hysteresis"] = LinearResidual(nd, w, 1.0, range(10, 90, 10),
                                          hysteresis=np.full((3, 2), 0.01))
    try:
        ctrls["user law"] = doc_law_module().PINotch()
    except ImportError as exc:  # an older tree: no user law
        print(f"(no user law: {exc})")
    plant = _plant_batch(p, short_ref.n_steps)
    print("closed loop, full plant chain, one core")
    print(f"open-loop plant batch {N_BATCH}: {plant / 1e6:.2f} M plant-steps/s (the ratios' unit)")
    print(f"{'controller':11s} {'single M/s':>10s} {'batch M/s':>10s} {'single/plant':>13s} "
          f"{'batch/plant':>12s}")
    rates = {}
    for name, ctrl in ctrls.items():
        simulate(warm, ctrl, p)
        simulate_batch(warm, ctrl, p, seeds=np.arange(4))
        t1 = best_of(lambda ctrl=ctrl: simulate(long_ref, ctrl, p, seed=0))
        tb = best_of(lambda ctrl=ctrl: simulate_batch(short_ref, ctrl, p,
                                                    seeds=np.arange(N_BATCH)))
        single = long_ref.n_steps / t1
        batch = N_BATCH * short_ref.n_steps / tb
        rates[name] = (single, batch)
        print(f"{name:11s} {single / 1e6:10.2f} {batch / 1e6:10.2f} {single / plant:13.3f} "
              f"{batch / plant:12.3f}")
    if "user law" in rates:
        (us, ub), (ns, nb) = rates["user law"], rates["smc_ndo"]
        print(f"user law / smc_ndo: single {us / ns:.2f}, batch {ub / nb:.2f} (target >= 0.8)")
    print("targets: >= 3 M steps/s single (recording every sample), >= 8 M batched")


if __name__ == "__main__":
    main()
