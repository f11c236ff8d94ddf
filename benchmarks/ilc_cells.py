"""ILC over SMC-NDO on every test cell: trial by trial, and against its base (docs/reports/ilc.md).

For each base (the gains of ``--gains FILE`` and/or the paper's) and each test
cell (star, logo and spiral as calibrated, at ×1, ×5, ×20 and ×50, on the
nominal plant), :func:`baselines.ilc.learn_ilc` learns with the default
:class:`baselines.ilc.ILCDesign` (chosen on validation curves by
``benchmarks/ilc_design.py``, never on these cells), its own noise seeds per
trial and per identification run; then the learned feed-forward and the base
alone run on the test noise seeds 0–4 (:func:`baselines.ilc.evaluate_ilc`).
Per cell: the true- and measured-pose RMSE ratio to the base per axis, the
measured RMSE of every trial and the worst trial-to-trial ratio, the
convergence bounds, saturation, divergence and the time taken; and the
*noise floor* of the ratio: the RMS of the base's true pose on each test seed
minus its true pose without sensor noise and ADC, over the base's true RMSE;
what the ratio would be if the ILC removed every repeating error and nothing
else (a feed-forward cannot remove the error the loop makes of the sensor's
noise). Beside each cell's worst trial-to-trial step is the spread that noise
alone makes: the learned feed-forward held fixed, run on the trials' noise
seeds. The ideal-plant check
(``StageParams.ideal()``, logo ×20) runs for each base.

Prints a table and the acceptance checks, writes ``ilc_cells.json`` and one
PNG per shape (measured-pose RMSE per trial over trial 0's, per axis, a line
per speed, a row per base) under ``--out``. Run:
``python benchmarks/ilc_cells.py --gains results/tune/gains.json [--paper]``
(no ``--gains``: the paper's gains only; about 10–40 s per cell on one core).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from baselines import make_controller, simulate  # noqa: E402
from baselines.gains_file import read_gains_file  # noqa: E402
from baselines.ilc import TEST_SEEDS, ILCDesign, evaluate_ilc, learn_ilc  # noqa: E402
from ztt_env import StageParams  # noqa: E402
from ztt_env.calibration import calibrated_reference  # noqa: E402
from ztt_env.metrics import DISPLAY_SCALE  # noqa: E402
from ztt_env.paper import AXES  # noqa: E402
from ztt_env.protocol import TEST_REFERENCES, TEST_SPEEDS  # noqa: E402

REFERENCES = TEST_REFERENCES
SPEEDS = TEST_SPEEDS
UNITS = DISPLAY_SCALE  # m -> µm, rad -> µrad
MAX_STEP = 1.05
TARGETS = {"logo": 0.3, "star": 0.7, "spiral": 0.7}  # mean ratio at x20 and x50


def noise_floor(ref: Any, ctrl: Any, plant: StageParams) -> tuple[np.ndarray, np.ndarray]:
    """The base's error that the sensor makes, and its error without sensor noise and ADC.

    Returns the RMS over the test seeds of ``q_true(seed) − q_true(quiet)`` (the
    error the loop makes of the sensor's noise, which no feed-forward removes)
    and the quiet run's true RMSE, both (3,) [m, rad], over the reference proper.
    """
    ms = ref.metric_start
    quiet = simulate(ref, ctrl, plant.replace(sensor_noise=False, quantization=False), seed=0)
    diff = [np.mean((simulate(ref, ctrl, plant, seed=s).q_true[ms:] - quiet.q_true[ms:]) ** 2,
                    axis=0) for s in TEST_SEEDS]
    return np.sqrt(np.mean(diff, axis=0)), quiet.metrics.rmse_true


def run_cell(base: str, ctrl: Any, name: str, speed: float, design: ILCDesign) -> dict:
    """Learn one cell, evaluate it on the test seeds; return its record (µm / µrad)."""
    ref = calibrated_reference(name, speed=speed)
    plant = StageParams()
    t0 = time.perf_counter()
    res = learn_ilc(ref, ctrl, plant, design=design)
    t_learn = time.perf_counter() - t0
    ev = evaluate_ilc(res, ctrl, plant, seeds=TEST_SEEDS)
    base_true = ev.base_rmse_true.mean(axis=0)
    floor, quiet = noise_floor(ref, ctrl, plant)
    floor = floor / base_true
    steps = res.step_ratios()
    # the learned feed-forward held fixed on the trials' noise seeds: the spread of
    # the measured RMSE from seed to seed, without any learning
    null = evaluate_ilc(res, ctrl, plant, seeds=res.seeds).rmse_measured
    null_steps = null[1:] / null[:-1]
    return {
        "base": base, "reference": name, "speed": speed, "n_steps": ref.n_steps,
        "base_rmse_true": (base_true * UNITS).tolist(),
        "base_rmse_measured": (ev.base_rmse_measured.mean(axis=0) * UNITS).tolist(),
        "ilc_rmse_true": (ev.rmse_true.mean(axis=0) * UNITS).tolist(),
        "ilc_rmse_measured": (ev.rmse_measured.mean(axis=0) * UNITS).tolist(),
        "ratio_true": ev.ratio_true.tolist(), "ratio_measured": ev.ratio_measured.tolist(),
        "mean_ratio_true": float(ev.ratio_true.mean()),
        "mean_ratio_measured": float(ev.ratio_measured.mean()),
        "noise_floor_ratio": floor.tolist(), "mean_noise_floor_ratio": float(floor.mean()),
        "quiet_base_rmse_true": (quiet * UNITS).tolist(),
        "trial_rmse_measured": (res.rmse_measured * UNITS).tolist(),
        "trial_rmse_true": (res.rmse_true * UNITS).tolist(),
        "max_step": steps.max(axis=0).tolist(), "monotone": bool(np.all(steps <= MAX_STEP)),
        "fixed_max_step": null_steps.max(axis=0).tolist(),
        "bound": res.filter.bound, "bound_crossval": res.filter.bound_crossval,
        "rate": res.filter.rate,
        "saturation_test": int(ev.saturation_count.sum()),
        "saturation_trials": int(res.saturation_count.sum()),
        "diverged": bool(res.diverged.any() or ev.diverged.any()),
        "time_learn_s": t_learn, "time_s": time.perf_counter() - t0,
    }


def run_ideal(base: str, ctrl: Any, design: ILCDesign) -> dict:
    """The ideal-plant check on the logo at ×20: last trial's true RMSE over the base's."""
    ref = calibrated_reference("logo", speed=20.0)
    t0 = time.perf_counter()
    res = learn_ilc(ref, ctrl, StageParams.ideal(), design=design)
    ratio = res.rmse_true[-1] / res.rmse_true[0]
    return {"base": base, "reference": "logo", "speed": 20.0, "ratio_true": ratio.tolist(),
            "trial_rmse_true": (res.rmse_true * UNITS).tolist(), "pass": bool(np.all(ratio < 0.01)),
            "bound": res.filter.bound, "bound_crossval": res.filter.bound_crossval,
            "time_s": time.perf_counter() - t0}


def acceptance(cells: list[dict], ideal: list[dict], base: str) -> list[tuple[str, bool, str]]:
    """The checks of docs/reports/ilc.md for one base (mean ratios of the true-pose RMSE)."""
    mine = [c for c in cells if c["base"] == base]
    out = []
    worst = max(max(c["max_step"]) for c in mine)
    over = [f"{c['reference']} x{c['speed']:g} {AXES[k]} {s:.3f} (the learned feed-forward "
            f"held fixed on the trial seeds: up to {c['fixed_max_step'][k]:.3f})" for c in mine
            for k, s in enumerate(c["max_step"]) if s > MAX_STEP]
    out.append((f"every trial's measured RMSE <= {MAX_STEP} x the previous (every cell, axis)",
                all(c["monotone"] for c in mine),
                f"worst step {worst:.3f}" + (f"; over: {', '.join(over)}" if over else "")))
    for name, target in TARGETS.items():
        sel = [c for c in mine if c["reference"] == name and c["speed"] in (20.0, 50.0)]
        if sel:
            vals = ", ".join(f"x{c['speed']:g} {c['mean_ratio_true']:.3f}" for c in sel)
            out.append((f"{name} at x20 and x50: mean ratio <= {target}",
                        all(c["mean_ratio_true"] <= target for c in sel), vals))
    worse = [f"{c['reference']} x{c['speed']:g} {c['mean_ratio_true']:.3f}" for c in mine
             if c["mean_ratio_true"] > 1.0]
    out.append(("no cell worse than its base (mean ratio <= 1)", not worse,
                ", ".join(worse) or "none"))
    axes_worse = [f"{c['reference']} x{c['speed']:g} {AXES[k]} {r:.3f}" for c in mine
                  for k, r in enumerate(c["ratio_true"]) if r > 1.0]
    out.append(("(per axis) no axis worse than its base", not axes_worse,
                ", ".join(axes_worse) or "none"))
    for row in ideal:
        if row["base"] == base:
            out.append(("ideal plant, logo x20: every axis below 1/100 of the base in "
                        f"{len(row['trial_rmse_true']) - 1} trials", row["pass"],
                        " ".join(f"{r:.4f}" for r in row["ratio_true"])))
    return out


def figures(cells: list[dict], out: Path) -> list[Path]:
    """One PNG per shape: measured RMSE per trial over trial 0's, per axis, per speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    bases = sorted({c["base"] for c in cells}, key=lambda b: b != "tuned")
    for name in REFERENCES:
        sel = [c for c in cells if c["reference"] == name]
        if not sel:
            continue
        fig, axs = plt.subplots(len(bases), 3, figsize=(12, 3.2 * len(bases)), squeeze=False,
                                sharex=True)
        for i, base in enumerate(bases):
            for c in (c for c in sel if c["base"] == base):
                tm = np.array(c["trial_rmse_measured"])
                tt = np.array(c["trial_rmse_true"])
                for k in range(3):
                    line, = axs[i, k].semilogy(tm[:, k] / tm[0, k], "o-", ms=3,
                                               label=f"x{c['speed']:g} measured")
                    axs[i, k].semilogy(tt[:, k] / tt[0, k], "--", color=line.get_color(),
                                       lw=0.8, label=f"x{c['speed']:g} true")
            for k in range(3):
                axs[i, k].set_title(f"{name}, {base} gains: {AXES[k]}")
                axs[i, k].grid(True, which="both", alpha=0.3)
                axs[i, k].set_xlabel("trial")
            axs[i, 0].set_ylabel("RMSE / trial 0")
        axs[0, 2].legend(fontsize=7, ncol=2)
        fig.tight_layout()
        p = out / f"ilc_trials_{name}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", help="gains.json of `ztt tune`: the 'tuned' base")
    ap.add_argument("--paper", action="store_true",
                    help="also the paper's gains (always, without --gains)")
    ap.add_argument("--references", nargs="*", default=list(REFERENCES), choices=REFERENCES)
    ap.add_argument("--speeds", nargs="*", type=float, default=list(SPEEDS))
    ap.add_argument("--no-ideal", action="store_true", help="skip the ideal-plant check")
    ap.add_argument("--out", default="results", help="directory of the JSON and PNGs")
    args = ap.parse_args(argv)
    bases: list[tuple[str, Any]] = []
    if args.gains:
        bases.append(("tuned", make_controller("smc_ndo",
                                               gains=read_gains_file(args.gains, "smc_ndo")[1])))
    if args.paper or not args.gains:
        bases.append(("paper", make_controller("smc_ndo")))
    design = ILCDesign()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cells: list[dict] = []
    ideal: list[dict] = []
    t_all = time.perf_counter()
    print(f"ILC design: {design}")
    print(f"{'base':6s} {'ref':6s} {'speed':>5s} | ratio true Z / θx / θy (mean) | ratio meas. "
          f"(mean) | floor | worst step | bound xval | time")
    for base, ctrl in bases:
        for name in args.references:
            for speed in args.speeds:
                c = run_cell(base, ctrl, name, speed, design)
                cells.append(c)
                rt, rm = c["ratio_true"], c["ratio_measured"]
                print(f"{base:6s} {name:6s} x{speed:<4g} | {rt[0]:.3f} {rt[1]:.3f} {rt[2]:.3f} "
                      f"({c['mean_ratio_true']:.3f}) | {rm[0]:.3f} {rm[1]:.3f} {rm[2]:.3f} "
                      f"({c['mean_ratio_measured']:.3f}) | {c['mean_noise_floor_ratio']:.3f} | "
                      f"{max(c['max_step']):.3f} | {c['bound']:.3f} {c['bound_crossval']:.3f} "
                      f"| {c['time_s']:.0f} s" + ("  DIVERGED" if c["diverged"] else ""),
                      flush=True)
        if not args.no_ideal:
            row = run_ideal(base, ctrl, design)
            ideal.append(row)
            print(f"{base:6s} ideal plant, logo x20: ratio true "
                  + " ".join(f"{r:.4f}" for r in row["ratio_true"])
                  + f" ({'pass' if row['pass'] else 'FAIL'}, {row['time_s']:.0f} s)", flush=True)
    checks = {base: acceptance(cells, ideal, base) for base, _ in bases}
    for base, rows in checks.items():
        print(f"\nacceptance, {base} gains:")
        for text, ok, detail in rows:
            print(f"  [{'pass' if ok else 'FAIL'}] {text}: {detail}")
    pngs = figures(cells, out)
    record = {"design": design.to_dict(), "test_noise_seeds": list(TEST_SEEDS),
              "gains": args.gains, "bases": [b for b, _ in bases], "cells": cells,
              "ideal": ideal,
              "acceptance": {b: [{"check": t, "pass": ok, "detail": d} for t, ok, d in rows]
                             for b, rows in checks.items()},
              "time_s": time.perf_counter() - t_all}
    path = out / "ilc_cells.json"
    path.write_text(json.dumps(record, indent=1))
    print(f"\nwrote {path} and " + ", ".join(str(p) for p in pngs)
          + f" ({record['time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
