"""Tuned vs paper SMC-NDO gains on shapes the tuning design never looked at.

The default training/validation design of ``ztt tune`` was settled after two
looks at the test set (docs/tuning.md, "How this design came about"). This
script checks it on references that informed nothing: sines at three speeds
and the staircase, nominal plant (noise seeds 0-4) and the 20 randomised test
plants. Usage: ``python benchmarks/heldout_shapes.py [GAINS_JSON]`` (default
``results/tune/gains.json``, as ``ztt tune smc_ndo --n-trials 200 --out
results/tune`` writes it).
"""

import json
import sys

from baselines import make_controller, simulate_batch
from ztt_env import StageParams
from ztt_env.protocol import test_plants
from ztt_env.references import make_reference

path = sys.argv[1] if len(sys.argv) > 1 else "results/tune/gains.json"
with open(path) as fh:
    g = json.load(fh)["gains"]["smc_ndo"]
paper, tuned = make_controller("smc_ndo"), make_controller("smc_ndo", g)
refs = {
    "sine 0.05 Hz": make_reference("sine", frequency=0.05),
    "sine 0.5 Hz": make_reference("sine", frequency=0.5, n_cycles=5),
    "sine 2 Hz": make_reference("sine", frequency=2.0, n_cycles=10),
    "staircase": make_reference("staircase"),
}
plants = test_plants()
for name, ref in refs.items():
    for label, plist, seeds in (("nominal", [StageParams()] * 5, list(range(5))),
                                ("20 plants", plants, [0] * 20)):
        bp = simulate_batch(ref, paper, plist, seeds=seeds)
        bt = simulate_batch(ref, tuned, plist, seeds=seeds)
        red = 100 * (1 - bt.rmse_true.mean(0) / bp.rmse_true.mean(0))
        print(f"{name:14s} {label:10s} true-RMSE reduction Z {red[0]:5.1f} %  θx {red[1]:5.1f} %"
              f"  θy {red[2]:5.1f} %  sat {int(bp.saturation_count.sum())}/"
              f"{int(bt.saturation_count.sum())}"
              f"  div {int(bp.diverged.sum())}/{int(bt.diverged.sum())}")
