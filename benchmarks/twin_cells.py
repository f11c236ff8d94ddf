"""The twin entry on every test cell, against its base, its noise floor and an exact twin.

For the nominal plant and the 20 test plants (docs/model.md §7), the twin entry's steps
(:mod:`ztt.scoreboard.twin_entry`): the default identification experiment with its own
noise seed, the fit, a plan per test reference and speed in that twin, then the plan on
the plant on the test noise seeds. Beside it, on the same runs:

- the tuned base alone (the shipped SMC-NDO gains), which the ratios divide by;
- the base's *noise floor* as ``benchmarks/ilc_cells.py`` defines it: the RMS over the
  seeds of the base's true pose minus its true pose without sensor noise and ADC, over
  the base's true RMSE (what a plan that removed every repeating error would reach);
- with ``--exact N``, on the nominal plant and the first ``N`` test plants, the plan
  learned in the plant's own noise-free copy (the ceiling a twin can reach) and the
  paper's SMC-NDO (the plan issue's targets are ratios to it).

A cell's ratio is the mean over its runs of the per-run, per-axis true-RMSE ratio
(:func:`ztt_env.score.cell_ratio`), then the mean over axes. It checks the plan issue's
acceptance: at x20 and x50 at most 0.2 on the logo and at most 1.15 x the floor on star
and spiral; at x1 and x5 at most 1.01 x the base; no run diverged, saturated or out of
the probes' range. A look at the test set that chooses nothing (docs/protocol-record.md).

Writes ``OUT/twin_cells.json`` after each plant (a second run skips the plants it holds,
so an interrupted run keeps what it finished), ``OUT/twin_cells.md`` and
``OUT/twin_cells.png``. Twins are cached as the entry caches them.

With ``--gains FILE`` (e.g. the loop for a plan of ``benchmarks/ship_plan_gains.py``)
the plans run over that SMC-NDO, the ratios still over the tuned base alone, and the
checks are the loop for a plan's: star and spiral at x1 and x5 at most 0.67, every cell
at most 1.

usage: python benchmarks/twin_cells.py [--plants N] [--speeds 1,5,20,50]
       [--references star,logo,spiral] [--exact N] [--gains default|FILE]
       [--processes 2] [--out DIR] [--report PAGE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from baselines import make_controller, simulate  # noqa: E402
from baselines.gains_file import read_gains_file  # noqa: E402
from baselines.plan import plan_feedforward, run_planned  # noqa: E402
from ztt.scoreboard.twin_entry import twin_of  # noqa: E402
from ztt_env import StageParams  # noqa: E402
from ztt_env.calibration import calibrated_reference  # noqa: E402
from ztt_env.protocol import (  # noqa: E402
    TEST_NOISE_SEEDS,
    TEST_PLANT_NOISE_SEED,
    TEST_REFERENCES,
    TEST_SPEEDS,
    test_plants,
)
from ztt_env.score import cell_ratio  # noqa: E402

REPORT = Path(__file__).resolve().parent.parent / "docs" / "reports" / "twin-cells.md"
LOGO_MAX = 0.2  # at x20 and x50
FLOOR_FACTOR = 1.15  # star and spiral at x20 and x50: at most this times the floor
SLOW_MAX = 1.01  # x1 and x5: at most this times the base
LOWNOISE_MAX = 0.67  # the loop for a plan: star and spiral at x1 and x5


def _runs(ref: Any, ctrl: Any, plant: StageParams, plan: Any, seeds: list[int],
          quiet: np.ndarray | None = None) -> dict:
    """True RMSEs (seeds, 3) [m, rad] and the bad-run counts of ``plan`` (None: the base).

    With ``quiet`` (a noise-free run's true pose, (T, 3)), also the noise floor per axis
    (the module docstring) under ``"floor"``.
    """
    rt, sat, probe, div, diff = [], 0, 0, 0, []
    ms = ref.metric_start
    for s in seeds:
        if plan is None:
            res = simulate(ref, ctrl, plant, seed=s)
        else:
            res = run_planned(ref, ctrl, plant, plan.offset, plan.effort, seed=s)
        rt.append(np.full(3, np.inf) if res.diverged else res.metrics.rmse_true)
        sat += res.metrics.saturation_count
        probe += res.metrics.probe_out_count
        div += int(res.diverged)
        if quiet is not None:
            diff.append(np.mean((res.q_true[ms:] - quiet[ms:]) ** 2, axis=0))
    out = {"rmse_true": np.array(rt), "saturated": int(sat), "probe_out": int(probe),
           "diverged": div}
    if quiet is not None:
        out["floor"] = np.sqrt(np.mean(diff, axis=0)) / out["rmse_true"].mean(0)
    return out


def plant_cells(label: str, plant: StageParams, seeds: list[int], refs: list[str],
                speeds: list[float], exact: bool, gains_file: str = "default") -> dict:
    """Every cell of one plant (the module docstring); RMSEs in µm, µrad.

    The plan runs over SMC-NDO with ``gains_file``'s gains; the ratios and the floor are
    the tuned base's (the shipped tuned gains) alone.
    """
    name, gains = read_gains_file("default")
    base = make_controller(name, gains=gains)
    loop = make_controller(*read_gains_file(gains_file, "smc_ndo"))
    paper = make_controller("smc_ndo")
    t0 = time.perf_counter()
    twin = twin_of(plant)
    t_fit = time.perf_counter() - t0
    cells = []
    for r in refs:
        for sp in speeds:
            ref = calibrated_reference(r, speed=sp)
            t1 = time.perf_counter()
            plan = plan_feedforward(ref, loop, twin)
            t_plan = time.perf_counter() - t1
            quiet = simulate(ref, base, plant.replace(sensor_noise=False, quantization=False),
                             seed=0).q_true
            b = _runs(ref, base, plant, None, seeds, quiet)
            p = _runs(ref, loop, plant, plan, seeds)
            cell: dict[str, Any] = {
                "reference": r, "speed": sp, "plan_time_s": t_plan, "chosen": plan.chosen,
                "base_rmse_true": (b["rmse_true"].mean(0) * 1e6).tolist(),
                "twin_rmse_true": (p["rmse_true"].mean(0) * 1e6).tolist(),
                "twin_ratio": cell_ratio(p["rmse_true"], b["rmse_true"]).tolist(),
                "floor_ratio": b["floor"].tolist(),
                "saturated": p["saturated"], "probe_out": p["probe_out"],
                "diverged": p["diverged"], "base_diverged": b["diverged"]}
            if exact:
                x = _runs(ref, loop, plant, plan_feedforward(ref, loop, plant), seeds)
                q = _runs(ref, paper, plant, None, seeds)
                cell["exact_ratio"] = cell_ratio(x["rmse_true"], b["rmse_true"]).tolist()
                cell["exact_over_paper"] = cell_ratio(x["rmse_true"], q["rmse_true"]).tolist()
                cell["base_over_paper"] = cell_ratio(b["rmse_true"], q["rmse_true"]).tolist()
            cells.append(cell)
    return {"plant": label, "seeds": seeds, "fit_time_s": t_fit,
            "time_s": time.perf_counter() - t0, "cells": cells}


def _bound(r: str, sp: float, floor: np.ndarray, lownoise: bool) -> tuple[np.ndarray, str]:
    """The bound of a cell's ratios, per plant, and its rule in words."""
    if lownoise:  # the loop for a plan: below today's floor where the noise rules
        if r in ("star", "spiral") and sp <= 5:
            return np.full_like(floor, LOWNOISE_MAX), f"<= {LOWNOISE_MAX}"
        return np.ones_like(floor), "<= 1"
    if sp >= 20:
        if r == "logo":
            return np.full_like(floor, LOGO_MAX), f"<= {LOGO_MAX}"
        return FLOOR_FACTOR * floor, f"<= {FLOOR_FACTOR} x floor"
    return np.full_like(floor, SLOW_MAX), f"<= {SLOW_MAX}"


def checks(plants: list[dict], lownoise: bool = False) -> list[dict]:
    """The acceptance checks per reference and speed, over every plant that ran.

    ``lownoise``: the loop for a plan's (star and spiral at x1 and x5 at most
    :data:`LOWNOISE_MAX`, every cell at most the tuned base) instead of the twin entry's.
    """
    out = []
    keys = sorted({(c["reference"], c["speed"]) for p in plants for c in p["cells"]})
    for r, sp in keys:
        cs = [c for p in plants for c in p["cells"] if (c["reference"], c["speed"]) == (r, sp)]
        ratio = np.array([np.mean(c["twin_ratio"]) for c in cs])
        floor = np.array([np.mean(c["floor_ratio"]) for c in cs])
        bound, rule = _bound(r, sp, floor, lownoise)
        bad = sum(bool(c["saturated"] or c["probe_out"] or c["diverged"]) for c in cs)
        nominal = [np.mean(c["twin_ratio"]) for p in plants if p["plant"] == "nominal"
                   for c in p["cells"] if (c["reference"], c["speed"]) == (r, sp)]
        out.append({"reference": r, "speed": sp, "rule": rule, "plants": len(cs),
                    "nominal_ratio": float(nominal[0]) if nominal else None,
                    "mean_ratio": float(ratio.mean()), "worst_ratio": float(ratio.max()),
                    "mean_floor": float(floor.mean()),
                    "worst_margin": float((ratio / bound).max()),
                    "failing_plants": [p["plant"] for p, ok in zip(
                        [p for p in plants for c in p["cells"]
                         if (c["reference"], c["speed"]) == (r, sp)], ratio <= bound,
                        strict=True) if not ok],
                    "faulty_plants": int(bad),
                    "pass": bool(np.all(ratio <= bound) and bad == 0)})
    return out


def exact_table(plants: list[dict]) -> list[dict]:
    """The exact-twin cells, mean over the plants that have them (ratios to the paper's)."""
    out = []
    keys = sorted({(c["reference"], c["speed"]) for p in plants for c in p["cells"]
                   if "exact_ratio" in c})
    for r, sp in keys:
        for group, sel in (("nominal", lambda p: p["plant"] == "nominal"),
                           ("test", lambda p: p["plant"] != "nominal")):
            cs = [c for p in plants if sel(p) for c in p["cells"]
                  if (c["reference"], c["speed"]) == (r, sp) and "exact_ratio" in c]
            if cs:
                out.append({"reference": r, "speed": sp, "plants": group, "n": len(cs),
                            "base_over_paper": float(np.mean([c["base_over_paper"] for c in cs])),
                            "exact_over_paper": float(np.mean([c["exact_over_paper"]
                                                               for c in cs])),
                            "exact_over_base": float(np.mean([c["exact_ratio"] for c in cs]))})
    return out


def markdown(data: dict) -> str:
    """The report page."""
    g = data.get("gains", "default")
    title = "The twin entry" if g == "default" else "The loop for a plan"
    cmd = data.get("command", f"python benchmarks/twin_cells.py --gains {g}")
    lines = [f"# {title} on the test cells", "",
             f"Written by `{cmd}` (its docstring says what runs). "
             "Ratios: the mean over axes of the per-axis true-RMSE ratio to the tuned base "
             "on the same runs, on the nominal plant and over the plants (the nominal one "
             "and the 20 test plants; inf: a run diverged); floor: the base's noise floor; "
             "faults: plants with a run that diverged, saturated or left the probes' range.",
             "", "| reference | speed | plants | rule | nominal | mean | worst | mean floor "
             "| worst / bound | faults | pass |", "|---" * 11 + "|"]
    for c in data["checks"]:
        nom = "—" if c.get("nominal_ratio") is None else f"{c['nominal_ratio']:.3f}"
        lines.append(f"| {c['reference']} | x{c['speed']:g} | {c['plants']} | {c['rule']} | "
                     f"{nom} | {c['mean_ratio']:.3f} | {c['worst_ratio']:.3f} | "
                     f"{c['mean_floor']:.3f} | {c['worst_margin']:.3f} | "
                     f"{c['faulty_plants']} | {'yes' if c['pass'] else 'no'} |")
    if data["exact"]:
        lines += ["", "Exact twins (each plant's own noise-free copy), ratios to the paper's "
                  "SMC-NDO on the same runs:", "",
                  "| reference | speed | plants | tuned base | base + exact plan | exact plan "
                  "/ base |", "|---|---|---|---|---|---|"]
        for c in data["exact"]:
            lines.append(f"| {c['reference']} | x{c['speed']:g} | {c['plants']} ({c['n']}) | "
                         f"{c['base_over_paper']:.3f} | {c['exact_over_paper']:.3f} | "
                         f"{c['exact_over_base']:.3f} |")
    times = [c["plan_time_s"] for p in data["plants"] for c in p["cells"]]
    fits = [p["fit_time_s"] for p in data["plants"]]
    lines += ["", f"Plans: {len(times)}, {np.median(times):.1f} s median, {max(times):.1f} s "
              f"longest; twins: {len(fits)} (fit or cache read), {max(fits):.1f} s longest.", ""]
    return "\n".join(lines)


def figure(data: dict, path: Path) -> None:
    """Per reference, the twin's ratio and the floor against speed, a dot per plant."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    refs = sorted({c["reference"] for p in data["plants"] for c in p["cells"]})
    fig, axes = plt.subplots(1, len(refs), figsize=(4.5 * len(refs), 3.6), squeeze=False)
    for ax, r in zip(axes[0], refs, strict=True):
        for p in data["plants"]:
            cs = [c for c in p["cells"] if c["reference"] == r]
            sp = [c["speed"] for c in cs]
            ax.plot(sp, [np.mean(c["twin_ratio"]) for c in cs], "o", ms=3, color="C0",
                    alpha=0.6, label="twin plan / base" if p is data["plants"][0] else None)
            ax.plot(sp, [np.mean(c["floor_ratio"]) for c in cs], "_", ms=9, color="C3",
                    label="noise floor" if p is data["plants"][0] else None)
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("speed factor")
        ax.set_title(r)
    axes[0][0].set_ylabel("true RMSE over the tuned base's")
    axes[0][0].legend(fontsize=8)
    fig.suptitle("The twin entry: each plant's plan, against its base and its noise floor")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=20, help="test plants (0-20)")
    ap.add_argument("--speeds", default=",".join(f"{s:g}" for s in TEST_SPEEDS))
    ap.add_argument("--references", default=",".join(TEST_REFERENCES))
    ap.add_argument("--exact", type=int, default=5, help="test plants with an exact twin too")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--gains", default="default",
                    help="the planned loop's SMC-NDO gains: default (tuned) or a gains file")
    ap.add_argument("--out", default="results/twin_cells")
    ap.add_argument("--report", default=str(REPORT),
                    help="the Markdown page written (its figure goes to docs/figures/)")
    ap.add_argument("--report-only", action="store_true",
                    help="write the page from OUT/twin_cells.json and stop")
    a = ap.parse_args(argv)
    if not 0 <= a.plants <= 20:
        ap.error(f"--plants {a.plants}: 0 to 20")
    speeds = [float(s) for s in a.speeds.split(",")]
    refs = a.references.split(",")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "twin_cells.json"
    if a.report_only:
        return _write(json.loads(path.read_text()), path, out, Path(a.report))
    old = json.loads(path.read_text()) if path.is_file() else {}
    run = {"gains": a.gains, "speeds": speeds, "references": refs}
    for k, v in run.items():  # resume only the same run
        if old and old.get(k, v) != v:
            ap.error(f"--{k}: {v!r}, but {path} holds a run with {old.get(k)!r}; give "
                     "another --out")
    done = old.get("plants", [])
    have = {p["plant"] for p in done}
    jobs = [("nominal", StageParams(), list(TEST_NOISE_SEEDS), True)]
    jobs += [(f"test {i}", p, [TEST_PLANT_NOISE_SEED], i < a.exact)
             for i, p in enumerate(test_plants()[: a.plants])]
    jobs = [j for j in jobs if j[0] not in have]
    print(f"twin cells: {len(jobs)} plants to run ({len(have)} already in {path}), "
          f"{len(refs)} references x {len(speeds)} speeds each; about 1-3 min per plant and "
          f"process (a cold twin adds its fit)", flush=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.processes) as pool:
        futs = [pool.submit(plant_cells, lab, p, s, refs, speeds, x, a.gains)
                for lab, p, s, x in jobs]
        for k, f in enumerate(as_completed(futs), 1):
            rec = f.result()
            done.append(rec)
            data = {**run, "command": " ".join(["python benchmarks/twin_cells.py",
                                                *(sys.argv[1:] if argv is None else argv)]),
                    "plants": sorted(done, key=lambda p: (p["plant"] != "nominal",
                                                          int(p["plant"].split()[-1])
                                                          if p["plant"] != "nominal" else 0))}
            path.write_text(json.dumps(data, indent=1))
            print(f"[{k}/{len(jobs)}] {rec['plant']}: {rec['time_s']:.0f} s "
                  f"({time.perf_counter() - t0:.0f} s so far)", flush=True)
    return _write(json.loads(path.read_text()), path, out, Path(a.report))


def _write(data: dict, path: Path, out: Path, report: Path) -> int:
    """Add the checks to the JSON, write the page and the figure; 0 if every check passes."""
    data["checks"] = checks(data["plants"], data.get("gains", "default") != "default")
    data["exact"] = exact_table(data["plants"])
    path.write_text(json.dumps(data, indent=1))
    fig = report.stem.replace("-", "_") + ".png"
    text = markdown(data) + f"\n![each plant's ratio and floor](../figures/{fig})\n"
    (out / "twin_cells.md").write_text(text)
    report.write_text(text)
    figure(data, out / "twin_cells.png")
    figure(data, report.parent.parent / "figures" / fig)
    print(markdown(data))
    return 0 if all(c["pass"] for c in data["checks"]) else 1


if __name__ == "__main__":
    sys.exit(main())
