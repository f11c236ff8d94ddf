"""How the ILC defaults were chosen: a sweep on validation curves only (docs/reports/ilc.md).

Every candidate design learns, over SMC-NDO with the gains of ``--gains FILE``
and/or the paper's (``--paper``; each is a *base*), on ``random`` curves of the
validation split (reference seeds 10 000–19 999, docs/model.md §7), one group per band of
:data:`ztt_env.protocol.BANDS_WITH_MOVES`, 2 s each:

- on the default plant: learn over the design's trials (noise seeds from
  :data:`baselines.ilc.TRIAL_SEED_BASE`), then evaluate the learned
  feed-forward and the base on the validation noise seeds 90 000–90 004 (never
  the test seeds 0–4); the figures of merit are the true-pose RMSE ratio to
  the base per axis, its mean, its worst axis, and the worst trial-to-trial
  ratio of the measured RMSE;
- on the ideal plant (``StageParams.ideal()``), on the curves of the fast and
  moves bands (whose base error is deterministic and far above the
  numerical floor, as the logo's at ×20): the true-pose RMSE of the last
  trial over the base's, worst axis (the algorithm against its own theory).

The rule, applied here and nowhere else: a design is *feasible* on a base when
its worst trial-to-trial step is at most 1.05, no axis of any curve is more
than 1 % worse than its base, and the ideal-plant ratio is below 0.01 on every
axis of those curves; its score is its mean ratio averaged over the bases.
Among the designs feasible on every base the one with the lowest score is
chosen, but it replaces the starting design (the first row) only if it lowers
the score by more than 0.005. Ablations (serial or parallel only,
diagonal, no weights, unpaired identification) are rows of the same table.

Run: ``python benchmarks/ilc_design.py [--gains FILE] [--paper] [--jobs 2] [--out
results/ilc_design.json]`` (3–4 min per design and base on one core).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from baselines import make_controller  # noqa: E402
from baselines.gains_file import read_gains_file  # noqa: E402
from baselines.ilc import ILCDesign, evaluate_ilc, learn_ilc  # noqa: E402
from ztt_env import StageParams  # noqa: E402
from ztt_env.protocol import BANDS_WITH_MOVES, random_references  # noqa: E402

VALIDATION_NOISE_SEEDS = range(90_000, 90_005)
SEEDS_PER_BAND = 2
IDEAL_SEEDS_PER_BAND = 1
IDEAL_BANDS = ("fast", "moves")
DURATION_S = 2.0
MAX_STEP = 1.05
MAX_AXIS_RATIO = 1.01
MAX_IDEAL_RATIO = 0.01
MIN_GAIN = 0.005

#: The starting design first, then one change at a time, then ablations.
CANDIDATES: list[tuple[str, dict[str, Any]]] = [
    ("start", {}),
    ("q 500 Hz, excitation 1 kHz", {"q_bandwidth_hz": 500.0, "excitation_band_hz": 1000.0}),
    ("q 1500 Hz, excitation 3 kHz", {"q_bandwidth_hz": 1500.0, "excitation_band_hz": 3000.0}),
    ("gain 0.3", {"gain": 0.3}),
    ("gain 0.7", {"gain": 0.7}),
    ("regularization 1e-2", {"regularization": 1e-2}),
    ("excitation x0.5", {"excitation_rms": (10e-9, 0.6e-6, 0.6e-6)}),
    ("excitation x2", {"excitation_rms": (40e-9, 2.4e-6, 2.4e-6)}),
    ("8 identification repeats", {"identification_repeats": 8}),
    ("prior off", {"prior_band_hz": 0.0}),
    ("prior 5 Hz", {"prior_band_hz": 5.0}),
    ("prior 20 Hz", {"prior_band_hz": 20.0}),
    ("prior 50 Hz", {"prior_band_hz": 50.0}),
    ("ablation: serial only", {"paths": ("reference",)}),
    ("ablation: parallel only", {"paths": ("effort",)}),
    ("ablation: diagonal", {"mimo": False}),
    ("ablation: no snr weight", {"snr_weight": False}),
    ("ablation: no trust weight", {"trust_sigma": 0.0}),
    ("ablation: unpaired identification", {"paired": False}),
]


def _curves(per_band: int) -> list[tuple[str, Any]]:
    out = []
    for b, band in enumerate(BANDS_WITH_MOVES):
        for s in range(per_band):
            seed = 10_000 + 100 * b + s
            out.append((band.name, random_references("validation", [seed], duration=DURATION_S,
                                                     **band.options())[0]))
    return out


def run_design(label: str, changes: dict[str, Any], gains: dict[str, Any] | None) -> dict:
    """Learn and evaluate one design on every validation curve (default and ideal plant)."""
    design = ILCDesign().replace(**changes)
    ctrl = make_controller("smc_ndo", gains=gains)
    t0 = time.perf_counter()
    rows = []
    for band, ref in _curves(SEEDS_PER_BAND):
        res = learn_ilc(ref, ctrl, StageParams(), design=design)
        ev = evaluate_ilc(res, ctrl, StageParams(), seeds=VALIDATION_NOISE_SEEDS)
        rows.append({"band": band, "reference_seed": ref.info["seed"],
                     "ratio_true": ev.ratio_true.tolist(),
                     "ratio_measured": ev.ratio_measured.tolist(),
                     "max_step": res.step_ratios().max(axis=0).tolist(),
                     "bound": res.filter.bound, "bound_crossval": res.filter.bound_crossval,
                     "rate": res.filter.rate,
                     "trial_rmse_measured": (res.rmse_measured * 1e6).tolist()})
    ideal = []
    for band, ref in _curves(IDEAL_SEEDS_PER_BAND):
        if band not in IDEAL_BANDS:
            continue
        res = learn_ilc(ref, ctrl, StageParams.ideal(), design=design)
        ideal.append({"band": band, "reference_seed": ref.info["seed"],
                      "ratio_true": (res.rmse_true[-1] / res.rmse_true[0]).tolist()})
    rt = np.array([r["ratio_true"] for r in rows])
    worst_step = float(max(max(r["max_step"]) for r in rows))
    worst_ideal = float(max(max(r["ratio_true"]) for r in ideal))
    feasible = (worst_step <= MAX_STEP and float(rt.max()) <= MAX_AXIS_RATIO
                and worst_ideal < MAX_IDEAL_RATIO)
    return {"label": label, "changes": {k: list(v) if isinstance(v, tuple) else v
                                        for k, v in changes.items()},
            "mean_ratio": float(rt.mean()), "worst_axis_ratio": float(rt.max()),
            "worst_step": worst_step, "worst_ideal_ratio": worst_ideal, "feasible": feasible,
            "per_band": {b.name: float(np.mean([np.mean(r["ratio_true"]) for r in rows
                                                if r["band"] == b.name]))
                         for b in BANDS_WITH_MOVES},
            "time_s": time.perf_counter() - t0, "rows": rows, "ideal": ideal}


def choose(results: list[dict]) -> dict:
    """Apply the rule of the module docstring to the per-design summaries; return one."""
    start = results[0]
    feasible = [r for r in results if r["feasible"]]
    if not feasible:
        return start
    best = min(feasible, key=lambda r: r["score"])
    if start["feasible"] and best["score"] > start["score"] - MIN_GAIN:
        return start
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", help="gains.json of `ztt tune`: the 'tuned' base")
    ap.add_argument("--paper", action="store_true",
                    help="the paper's gains as a base too (always, without --gains)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--only", nargs="*", help="labels to run (default all)")
    ap.add_argument("--out", default="results/ilc_design.json")
    args = ap.parse_args(argv)
    bases: list[tuple[str, Any]] = []
    if args.gains:
        bases.append(("tuned", read_gains_file(args.gains, "smc_ndo")[1]))
    if args.paper or not args.gains:
        bases.append(("paper", None))
    cands = [c for c in CANDIDATES if not args.only or c[0] in args.only]
    jobs = [(label, ch, base, gains) for label, ch in cands for base, gains in bases]
    runs: dict[tuple[str, str], dict] = {}
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futs = [pool.submit(run_design, label, ch, gains) for label, ch, _, gains in jobs]
        for (label, _, base, _), fut in zip(jobs, futs, strict=True):
            r = fut.result()
            r["base"] = base
            runs[(label, base)] = r
            print(f"{label:36s} {base:6s} mean {r['mean_ratio']:.4f} worst axis "
                  f"{r['worst_axis_ratio']:.3f} worst step {r['worst_step']:.3f} ideal "
                  f"{r['worst_ideal_ratio']:.4f} {'feasible' if r['feasible'] else 'infeasible'}"
                  f" ({r['time_s']:.0f} s) "
                  + " ".join(f"{k} {v:.3f}" for k, v in r["per_band"].items()), flush=True)
    summary = []
    for label, _ in cands:
        per = [runs[(label, b)] for b, _ in bases]
        summary.append({"label": label, "changes": per[0]["changes"],
                        "score": float(np.mean([r["mean_ratio"] for r in per])),
                        "feasible": all(r["feasible"] for r in per),
                        "per_base": {r["base"]: {k: r[k] for k in (
                            "mean_ratio", "worst_axis_ratio", "worst_step", "worst_ideal_ratio",
                            "feasible", "per_band")} for r in per}})
    chosen = choose(summary)
    for row in summary:
        print(f"{row['label']:36s} score {row['score']:.4f} "
              f"{'feasible' if row['feasible'] else 'infeasible'}")
    print(f"chosen: {chosen['label']} {chosen['changes']}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "gains": args.gains, "bases": [b for b, _ in bases], "controller": "smc_ndo",
        "duration_s": DURATION_S, "bands": [b.name for b in BANDS_WITH_MOVES],
        "seeds_per_band": SEEDS_PER_BAND, "ideal_bands": list(IDEAL_BANDS),
        "validation_noise_seeds": list(VALIDATION_NOISE_SEEDS),
        "rule": {"max_step": MAX_STEP, "max_axis_ratio": MAX_AXIS_RATIO,
                 "max_ideal_ratio": MAX_IDEAL_RATIO, "min_gain": MIN_GAIN},
        "default_design": ILCDesign().to_dict(), "chosen": chosen["label"],
        "summary": summary, "runs": list(runs.values())}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
