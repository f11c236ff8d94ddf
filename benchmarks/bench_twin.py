"""Time of `ztt identify`'s default fit and of `ztt simulate` of the default experiment.

Both run through the command line on files in a temporary directory, after one warm-up
run that compiles the kernels (or loads them from the cache). Beside them, in the same
minutes, the compiled plant's speed on one core (a batch of one, the default
experiment's length), so that a slow machine shows as a slow baseline too.

usage: python benchmarks/bench_twin.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from ztt.cli import main as ztt
from ztt_env import RandomizationSpec, StageParams
from ztt_env.plant import Plant


def timed(argv: list[str]) -> float:
    t0 = time.perf_counter()
    assert ztt(argv) == 0
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args()
    plant = StageParams().randomize(5011, RandomizationSpec(
        omega_rel=0.2, zeta_rel=0.3, gain_rel=0.2, bouc_wen_rel=0.3, coupling_abs=0.08))
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "plant.json").write_text(json.dumps(plant.to_dict()))
        design, run = str(d / "design.csv"), str(d / "run.csv")
        sim = ["simulate", "--plant", str(d / "plant.json"), "--voltages", design, "--out",
               run]
        fit = ["identify", run, "--out", str(d / "twin"), "--no-figures"]
        print("warm-up (compiles or loads the kernels) ...", flush=True)
        timed(["identify", "--design", design])
        timed(sim)
        timed(fit)
        t_sim, t_fit, rate = [], [], []
        for _ in range(a.repeats):
            u = np.zeros((300_000, 3))
            t0 = time.perf_counter()
            Plant(plant).advance(u)
            rate.append(3e5 / (time.perf_counter() - t0))
            t_sim.append(timed(sim))
            t_fit.append(timed(fit))
    print(f"\n{'what':44s} {'best':>8s} {'median':>8s}")
    print(f"{'ztt simulate, default experiment (30 s) [s]':44s} {min(t_sim):8.2f} "
          f"{np.median(t_sim):8.2f}")
    print(f"{'ztt identify, default fit [s]':44s} {min(t_fit):8.2f} {np.median(t_fit):8.2f}")
    print(f"{'plant alone, one core [M steps/s]':44s} {max(rate) / 1e6:8.2f} "
          f"{np.median(rate) / 1e6:8.2f}")


if __name__ == "__main__":
    main()
