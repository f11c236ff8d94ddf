"""Tuned vs paper SMC-NDO gains on shapes the tuning design never looked at.

The default training/validation design of ``ztt tune`` was settled after two
looks at the test set (docs/tuning.md, "How this design came about"). This
script checks it on references that informed nothing: sines at three speeds
and the staircase, nominal plant (noise seeds 0-4) and the 20 randomised test
plants, through the scoreboard (``ztt.experiments.scoreboard``, which takes
:class:`~ztt_env.references.Reference` objects beside the test names). Usage:
``python benchmarks/heldout_shapes.py [GAINS_JSON]`` (default
``results/tune/gains.json``, as ``ztt tune smc_ndo --n-trials 200 --out
results/tune`` writes it).
"""

import dataclasses
import sys

from ztt.experiments.scoreboard import (
    ScoreboardConfig,
    baseline_entry,
    run_scoreboard,
    tuned_entries,
)
from ztt_env.references import make_reference

path = sys.argv[1] if len(sys.argv) > 1 else "results/tune/gains.json"
tuned = [e for e in tuned_entries([path]) if e.controller == "smc_ndo"]
shapes = {
    "sine 0.05 Hz": make_reference("sine", frequency=0.05),
    "sine 0.5 Hz": make_reference("sine", frequency=0.5, n_cycles=5),
    "sine 2 Hz": make_reference("sine", frequency=2.0, n_cycles=10),
    "staircase": make_reference("staircase"),
}
refs = [dataclasses.replace(r, name=label) for label, r in shapes.items()]
cfg = ScoreboardConfig(entries=[baseline_entry("smc_ndo"), *tuned], references=refs)
data = run_scoreboard(cfg, progress=False, log=lambda s: None)
paper = {(c["reference"], c["plants"]): c for c in data["cells"] if c["entry"] == "smc_ndo"}
for c in data["cells"]:
    if c["entry"] == "smc_ndo":
        continue
    p = paper[(c["reference"], c["plants"])]
    # reduction of the mean true-pose RMSE; beside it the scoreboard's ratio (mean per run)
    red = {a: 100 * (1 - c["rmse_true"][a] / p["rmse_true"][a]) for a in c["rmse_true"]}
    print(f"{c['reference']:14s} {c['plants']:8s} true-RMSE "
          f"reduction Z {red['Z']:5.1f} %  θx {red['theta_x']:5.1f} %  θy {red['theta_y']:5.1f} %"
          f"  ratio {c['ratio_mean']:.3f}  sat {p['saturated']}/{c['saturated']}"
          f"  div {p['diverged']}/{c['diverged']}")
