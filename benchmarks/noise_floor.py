"""How much of a base controller's error on the test shapes is the sensor's (docs/agents.md).

For SMC-NDO with the paper's gains (or the gains of ``--gains FILE``), on star,
logo and spiral as calibrated at the test speeds (``TEST_SPEEDS``), on the
nominal plant, it measures the true-pose RMSE per axis twice:

- with the plant as specified: sensor noise (noise seeds 0–4, the test
  protocol's) and 16-bit ADC quantisation;
- with both off (``StageParams(sensor_noise=False, quantization=False)``):
  what is left is the deterministic tracking error.

The noise-driven share of the mean-square error, ``1 − (rmse_clean /
rmse)²``, says how much of the error a residual can remove only by reshaping
how the loop passes the sensor's noise to the stage (the feedback), not by
anticipating the reference (the feed-forward). Prints a table and writes
``results/noise_floor.json``. Run:
``python benchmarks/noise_floor.py [--gains FILE]`` (a few seconds).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from baselines import make_controller, simulate  # noqa: E402
from baselines.gains_file import read_gains_file  # noqa: E402
from ztt_env.calibration import calibrated_reference  # noqa: E402
from ztt_env.metrics import DISPLAY_SCALE  # noqa: E402
from ztt_env.params import StageParams  # noqa: E402
from ztt_env.protocol import TEST_NOISE_SEEDS, TEST_REFERENCES, TEST_SPEEDS  # noqa: E402

OUT = Path("results") / "noise_floor.json"
UNITS = DISPLAY_SCALE  # m -> µm, rad -> µrad


def measure(gains_file: str | None) -> list[dict[str, Any]]:
    """Run SMC-NDO on each test shape and speed, with and without sensor noise.

    Parameters
    ----------
    gains_file : str or None
        A ``ztt tune`` gains file; None: the paper's gains.

    Returns
    -------
    list of dict
        Per test shape and speed: ``reference``, ``speed``, ``rmse_true`` (mean
        over the noise seeds) and ``rmse_true_noise_free``, each 3 floats
        [µm, µrad, µrad], and ``noise_share`` (3 floats, 1 − their squared ratio).
    """
    gains = None if gains_file is None else read_gains_file(gains_file, "smc_ndo")[1]
    ctrl = make_controller("smc_ndo", gains=gains)
    plant = StageParams()
    clean = dataclasses.replace(plant, sensor_noise=False, quantization=False)
    rows = []
    for name in TEST_REFERENCES:
        for speed in TEST_SPEEDS:
            ref = calibrated_reference(name, speed=speed)
            noisy = np.mean([simulate(ref, ctrl, plant, seed=s).metrics.rmse_true
                             for s in TEST_NOISE_SEEDS], axis=0)
            quiet = simulate(ref, ctrl, clean, seed=0).metrics.rmse_true
            share = 1.0 - (quiet / noisy) ** 2
            rows.append({"reference": name, "speed": float(speed),
                         "rmse_true": (noisy * UNITS).tolist(),
                         "rmse_true_noise_free": (quiet * UNITS).tolist(),
                         "noise_share": share.tolist()})
    return rows


def main() -> None:
    """Print the table and write :data:`OUT`."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", default=None, help="tuned gains (ztt tune's gains.json)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = measure(args.gains)
    print("true-pose RMSE of SMC-NDO (Z µm, θx µrad, θy µrad), nominal plant; noise share "
          "= 1 - (noise-free / with noise)²")
    print(f"{'reference':<8} {'speed':>5}  {'with noise':<30} {'noise-free':<30} noise share")
    for r in rows:
        fmt = ", ".join
        print(f"{r['reference']:<8} x{r['speed']:<4g}  "
              f"{fmt(f'{x:.4g}' for x in r['rmse_true']):<30} "
              f"{fmt(f'{x:.4g}' for x in r['rmse_true_noise_free']):<30} "
              f"{fmt(f'{x:.2f}' for x in r['noise_share'])}")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"gains": args.gains, "noise_seeds": list(TEST_NOISE_SEEDS),
                               "rows": rows}, indent=2) + "\n")
    print(f"wrote {OUT} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
