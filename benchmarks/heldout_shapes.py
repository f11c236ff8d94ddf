"""Tuned vs paper SMC-NDO gains on shapes the tuning design never looked at.

The training and validation design of ``ztt tune`` (docs/tuning.md) is
checked here on references that informed nothing: the hysteresis sine
(0.05 Hz, 2 cycles, 0.8 of the default amplitudes) at the protocol's four
speeds ×1, ×5, ×20 and ×50 (``ztt_env.protocol.TEST_SPEEDS``: 0.05, 0.25, 1
and 2.5 Hz, the duration divided by k) and the resolution staircase, on the
nominal plant (noise seeds 0-4) and the 20 randomised test plants. Prints per
shape and plant set the reduction of the true-pose RMSE per axis, the
saturated and probe-out samples and the diverged runs (paper/tuned). Usage:
``python benchmarks/heldout_shapes.py [GAINS]`` (default ``default``, the
shipped tuned gains; or a ``ztt tune`` gains.json).
"""

import sys

from baselines import make_controller, simulate_batch
from baselines.gains_file import read_gains_file
from ztt_env import StageParams
from ztt_env.protocol import TEST_NOISE_SEEDS, TEST_SPEEDS, test_plants
from ztt_env.references import make_reference

BASE_FREQUENCY = 0.05  # Hz, the sine's default

path = sys.argv[1] if len(sys.argv) > 1 else "default"
_, gains = read_gains_file(path, "smc_ndo")
paper, tuned = make_controller("smc_ndo"), make_controller("smc_ndo", gains)
refs = {f"sine x{k:g} ({BASE_FREQUENCY * k:g} Hz)":
        make_reference("sine", frequency=BASE_FREQUENCY * k) for k in TEST_SPEEDS}
refs["staircase"] = make_reference("staircase")
plants = test_plants()
nominal = [StageParams()] * len(TEST_NOISE_SEEDS)
for name, ref in refs.items():
    for label, plist, seeds in (("nominal", nominal, list(TEST_NOISE_SEEDS)),
                                (f"{len(plants)} plants", plants, [0] * len(plants))):
        bp = simulate_batch(ref, paper, plist, seeds=seeds)
        bt = simulate_batch(ref, tuned, plist, seeds=seeds)
        red = 100 * (1 - bt.rmse_true.mean(0) / bp.rmse_true.mean(0))
        print(f"{name:22s} {label:10s} true-RMSE reduction Z {red[0]:5.1f} %  θx {red[1]:5.1f} %"
              f"  θy {red[2]:5.1f} %  sat {int(bp.saturation_count.sum())}/"
              f"{int(bt.saturation_count.sum())}  probe {int(bp.probe_out_count.sum())}/"
              f"{int(bt.probe_out_count.sum())}  div {int(bp.diverged.sum())}/"
              f"{int(bt.diverged.sum())}")
