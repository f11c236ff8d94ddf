"""Open-loop plant throughput on one core: single whole run and a batch of 256.

Prints steps per second; asserts nothing. Run: ``python benchmarks/bench_plant.py``.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ztt_env import StageParams  # noqa: E402
from ztt_env.plant import Plant  # noqa: E402


def _rate(plant: Plant, efforts: np.ndarray, record: bool = True, repeats: int = 3) -> float:
    fn = plant.run if record else plant.advance
    fn(efforts[:, :10])  # compile / warm up
    best = np.inf
    for _ in range(repeats):
        plant.reset(0)
        t0 = time.perf_counter()
        fn(efforts)
        best = min(best, time.perf_counter() - t0)
    return efforts.shape[0] * efforts.shape[1] / best


def main() -> None:
    """Measure and print plant steps per second."""
    rng = np.random.default_rng(0)
    params = StageParams()
    n_single = 2_000_000
    u1 = rng.normal(0.0, 5.0, size=(1, n_single, 3))
    single = _rate(Plant(params, seed=0), u1)
    n_batch, t_batch = 256, 20_000
    ub = rng.normal(0.0, 5.0, size=(n_batch, t_batch, 3))
    single_nr = _rate(Plant(params, seed=0), u1, record=False)
    batch = _rate(Plant(params, n_envs=n_batch, seed=0), ub)
    batch_nr = _rate(Plant(params, n_envs=n_batch, seed=0), ub, record=False)
    print("open-loop plant, full docs/model.md chain (hysteresis, coupling, noise, ADC), one core")
    print(f"  single plant, recording every sample : {single / 1e6:6.2f} M steps/s (target >= 5)")
    print(f"  single plant, state only             : {single_nr / 1e6:6.2f} M steps/s")
    print(f"  batch of {n_batch}, recording every sample : {batch / 1e6:6.2f} M plant-steps/s "
          "(target >= 10)")
    print(f"  batch of {n_batch}, state only             : {batch_nr / 1e6:6.2f} M plant-steps/s")


if __name__ == "__main__":
    main()
