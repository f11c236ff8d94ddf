"""Env throughput: ZTTStage-v2 beside Pendulum-v1, and the native vector env beside
SyncVectorEnv. Prints numbers (each the best of 5 timed runs); asserts nothing.
Run: ``python benchmarks/bench_env.py``.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

ENV_ID = "ztt_env:ZTTStage-v2"


def _steps_per_s(env: gym.Env | gym.vector.VectorEnv, n: int, action: np.ndarray,
                 repeats: int = 5) -> float:
    """Agent steps per second: the best of ``repeats`` timed runs of ``n`` steps.

    The best run, as ``timeit`` advises: on a shared machine the slower runs
    measure the neighbours, not the code. A single env is reset when its
    episode ends; a vector env resets its sub-envs itself (autoreset), so its
    loop only steps.
    """
    vector = isinstance(env, gym.vector.VectorEnv)
    env.reset(seed=0)
    for _ in range(50):
        env.step(action)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        if vector:
            for _ in range(n):
                env.step(action)
        else:
            for _ in range(n):
                _, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    env.reset()
        best = min(best, time.perf_counter() - t0)
    return n / best


def main() -> None:
    """Measure and print env steps per second."""
    kw = {"reference": "random", "episode_duration": 10.0}
    ztt1 = _steps_per_s(gym.make(ENV_ID, control_decimation=1, **kw), 5000,
                        np.zeros(3, np.float32))
    pend = _steps_per_s(gym.make("Pendulum-v1"), 5000, np.zeros(1, np.float32))
    ztt10 = _steps_per_s(gym.make(ENV_ID, **kw), 3000, np.zeros(3, np.float32))
    n = 256
    native = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                          control_decimation=1, **kw)
    nat = _steps_per_s(native, 1000, np.zeros((n, 3), np.float32)) * n
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID, control_decimation=1, **kw)
                                     for _ in range(n)])
    syn = _steps_per_s(sync, 20, np.zeros((n, 3), np.float32)) * n
    print(f"ZTTStage-v2, control_decimation=1 : {ztt1:10.0f} agent steps/s")
    print(f"Pendulum-v1 (same run)            : {pend:10.0f} steps/s")
    print(f"ZTTStage-v2, decimation 10        : {ztt10 * 10:10.0f} plant steps/s")
    print(f"native vector env, 256 envs, dec 1: {nat:10.0f} env-steps/s")
    print(f"SyncVectorEnv, 256 envs, dec 1    : {syn:10.0f} env-steps/s  "
          f"(native/sync = {nat / syn:.1f}x)")
    print("targets: single >= Pendulum-v1; native >= 50x sync and >= 3e6 env-steps/s")


if __name__ == "__main__":
    main()
