"""The plan's learning design: candidates compared on validation curves only.

A plan (:func:`baselines.plan.plan_feedforward`) learns in a noise-free twin, so its
design can drop what only a noisy stage needs. Each candidate design plans, over the
tuned SMC-NDO (the shipped gains), every ``random`` curve of the validation split
(2 per band of :data:`ztt_env.protocol.BANDS_WITH_MOVES`, 2 s each) in the identified
twins of three validation plants (the nominal plant and two randomised ones of
:func:`tuning.objective.validation_plant_seed`; each twin fitted to the default
identification experiment, as the scoreboard's twin entry does, and cached), then plays
the plan on the plant with the curve's validation noise seed. The figure of merit is the
true-pose RMSE over the base alone on the same run, averaged over runs and axes
(:func:`ztt_env.score.score`); the cost is the closed-loop runs one plan simulates.

On these curves paired and unpaired identification with ten trials score within 1 % of
each other, overall and in every band (eight trials lose 6 % in the fast20 and fast50
bands), so this set does not tell them apart; the logo at ×50 does (one run per channel
leaves the twin entry at 0.35 of the tuned base there, the pair 0.12;
docs/protocol-record.md), and the plan keeps the paired runs and ten trials
(:data:`baselines.plan.PLAN_DESIGN`). The table is the record of that comparison.

Run: ``python benchmarks/plan_design.py [--out results/plan_design.json]`` (about 10 min
on one core, plus 12 s per twin not yet cached).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from baselines import make_controller
from baselines.gains_file import read_gains_file
from baselines.ilc import ILCDesign, identification_runs
from baselines.plan import plan_feedforwards, run_planned
from tuning.objective import reference_set, validation_plant_seed
from ztt.scoreboard.twin_entry import twin_of
from ztt_env.files import write_json_atomic
from ztt_env.protocol import BANDS_WITH_MOVES
from ztt_env.score import run_ratios, score

#: Every candidate is the ILC's default design with two identification repeats
#: (:data:`START`) and these fields.
CANDIDATES: dict[str, dict[str, Any]] = {
    "paired, 10 trials": {"paired": True, "trials": 10},
    "unpaired, 10 trials": {"paired": False, "trials": 10},
    "unpaired, 8 trials": {"paired": False, "trials": 8},
    "unpaired, 6 trials": {"paired": False, "trials": 6},
}
START = ILCDesign(identification_repeats=2)
PER_BAND, N_PLANTS, DURATION_S = 2, 3, 2.0


def runs_per_plan(design: Any) -> int:
    """Closed-loop runs of one plan: identification, base trial and learning trials."""
    return identification_runs(design) + design.trials + 1


def evaluate(label: str, changes: dict[str, Any], refs: list, plants: list, twins: list,
             seeds: np.ndarray, base: Any, base_rmse: np.ndarray) -> dict[str, Any]:
    """Plan every curve in every twin with one design; score the plans on the plants."""
    design = START.replace(**changes)
    t0 = time.process_time()
    rt = np.zeros((len(refs), len(plants), 3))
    for i, ref in enumerate(refs):
        for j, plan in enumerate(plan_feedforwards(ref, base, twins, design)):
            res = run_planned(ref, base, plants[j], plan.offset, plan.effort,
                              seed=int(seeds[i, j]))
            rt[i, j] = np.inf if res.diverged else res.metrics.rmse_true
        print(f"  {label}: curve {i + 1}/{len(refs)}", flush=True)
    ratios = run_ratios(rt, base_rmse)
    bands = [b.name for b in BANDS_WITH_MOVES]
    return {"label": label, "changes": changes, "runs_per_plan": runs_per_plan(design),
            "cpu_s": time.process_time() - t0, "score": score(ratios),
            "worst_axis": float(ratios.mean(axis=(0, 1)).max()),
            "bands": {b: score(ratios[k::len(bands)]) for k, b in enumerate(bands)}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/plan_design.json")
    args = ap.parse_args(argv)
    name, gains = read_gains_file("default")
    base = make_controller(name, gains)
    rs = reference_set("validation", PER_BAND * len(BANDS_WITH_MOVES), N_PLANTS,
                       plant_seed=validation_plant_seed(0), bands=BANDS_WITH_MOVES,
                       duration=DURATION_S)
    print(f"plan_design: {len(CANDIDATES)} designs x {len(rs.references)} validation curves "
          f"x {len(rs.plants)} validation plants (about 10 min on one core)", flush=True)
    twins = [twin_of(p) for p in rs.plants]
    base_rmse = np.array([[run_planned(r, base, p, None, None, seed=int(rs.noise_seeds[i, j]))
                           .metrics.rmse_true for j, p in enumerate(rs.plants)]
                          for i, r in enumerate(rs.references)])
    rows = [evaluate(label, ch, rs.references, rs.plants, twins, rs.noise_seeds, base,
                     base_rmse) for label, ch in CANDIDATES.items()]
    print(f"\n{'design':30s} {'runs/plan':>9s} {'cpu s':>7s} {'score':>7s} {'worst':>7s}  "
          + " ".join(f"{b:>9s}" for b in rows[0]["bands"]))
    for r in rows:
        print(f"{r['label']:30s} {r['runs_per_plan']:9d} {r['cpu_s']:7.1f} {r['score']:7.4f} "
              f"{r['worst_axis']:7.4f}  " + " ".join(f"{v:9.4f}" for v in r["bands"].values()))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out, {"rows": rows, "curves": len(rs.references),
                            "plants": len(rs.plants)})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
