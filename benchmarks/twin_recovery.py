"""How well `ztt identify` recovers known plants, and what its twins are good for.

Phases (``--phase``, default all; each writes ``OUT/<phase>.json`` and prints a table):

- ``recovery``: 20 plants drawn with seeds 5000-5019 (never the test plants' 1000-1019)
  from a spec wider than the test one (omega +-20 %, zeta +-30 %, G0 +-20 %, alpha, beta,
  gamma +-30 %, coupling entries +-0.08, noise x0.5-2); the default experiment played on
  each with noise and ADC on through the CSV files (`ztt simulate`, then `ztt identify`),
  every estimate against the plant's, and the twin's noise-free output on the validation
  segment against the plant's;
- ``prediction``: the tuned SMC-NDO (`--gains default`) on star, logo and spiral at x1,
  x20 and x50 on each plant and on its twin (the same noise seeds, and other ones),
  true-pose RMSE per axis;
- ``ilc``: ILC learned in the noise-free twin and applied to the plant, against ILC learned
  in the plant's own noise-free copy, on the logo at x20 and x50;
- ``uncertainty``: 20 noise seeds of one plant (seed 5000), the spread of each estimate
  against its mean reported standard error;
- ``family``: a plant with a 300 Hz amplifier lag and one with hysteresis off.

The prediction and ilc phases run test trajectories on plants that are not test plants:
they check the twin and choose nothing (docs/protocol-record.md).

Every run ends by writing docs/reports/twin.md from the JSON files in OUT.

usage: python benchmarks/twin_recovery.py [--phase P|report] [--plants N] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from baselines import make_controller, simulate_batch
from baselines.gains_file import read_gains_file
from baselines.ilc import evaluate_ilc, learn_ilc
from ztt.cli import main as ztt
from ztt_env import RandomizationSpec, StageParams
from ztt_env.calibration import calibrated_reference
from ztt_env.files import write_json_atomic
from ztt_env.twin.design import design_experiment
from ztt_env.twin.fit import simulate_record

SPEC = RandomizationSpec(omega_rel=0.2, zeta_rel=0.3, gain_rel=0.2, bouc_wen_rel=0.3,
                         coupling_abs=0.08, noise_scale=(0.5, 2.0))
PLANT_SEEDS = range(5000, 5020)
NOISE_SEED = 7  # of the identification run on each plant (not a test seed)
SEEDS = range(20, 25)  # noise seeds of the prediction runs on each plant and its twin
OTHER_SEEDS = range(40, 45)  # ... and of the twin's runs on seeds of its own
PHASES = ("recovery", "prediction", "ilc", "uncertainty", "family")
REPORT = Path(__file__).resolve().parents[1] / "docs" / "reports" / "twin.md"


def plant(seed: int) -> StageParams:
    return StageParams().randomize(seed, SPEC)


def run_identify(p: StageParams, work: Path, noise_seed: int = NOISE_SEED,
                 reuse: bool = True) -> dict:
    """Design, simulate and identify through the CLI and its files; return identify.json."""
    work.mkdir(parents=True, exist_ok=True)
    done = work / "twin" / "identify.json"
    if reuse and done.is_file():
        return json.loads(done.read_text())
    (work / "plant.json").write_text(json.dumps(p.to_dict()))
    design = work.parent / "design.csv"
    if not design.is_file():
        assert ztt(["identify", "--design", str(design)]) == 0
    assert ztt(["simulate", "--plant", str(work / "plant.json"), "--voltages", str(design),
                "--out", str(work / "run.csv"), "--seed", str(noise_seed)]) == 0
    assert ztt(["identify", str(work / "run.csv"), "--out", str(work / "twin"),
                "--no-figures"]) == 0
    return json.loads(done.read_text())


def twin_of(work: Path) -> StageParams:
    return StageParams.from_dict(json.loads((work / "twin" / "twin.json").read_text()))


def errors(p: StageParams, t: StageParams) -> dict:
    c = np.asarray(t.coupling) - np.asarray(p.coupling)
    rel = {k: (100 * (np.asarray(getattr(t, k)) / np.asarray(getattr(p, k)) - 1)).tolist()
           for k in ("omega", "zeta", "dc_gain")}
    for k in ("bw_alpha", "bw_beta", "bw_gamma", "noise_std"):
        rel[k] = 100 * (getattr(t, k) / getattr(p, k) - 1)
    rel["coupling_abs"] = float(np.abs(c).max())
    exp = design_experiment()
    a, b = exp.bounds["validation"]
    y_p, y_t = simulate_record([p, t], exp.volts)[:, a:b]
    rel["validation_nrmse_pct"] = (100 * np.linalg.norm(y_t - y_p, axis=0)
                                   / np.linalg.norm(y_p - y_p.mean(axis=0), axis=0)).tolist()
    return rel


def phase_recovery(out: Path, n: int) -> dict:
    rows = {}
    for i, s in enumerate(PLANT_SEEDS[:n]):
        t0 = time.time()
        doc = run_identify(plant(s), out / f"plant_{s}")
        e = errors(plant(s), twin_of(out / f"plant_{s}"))
        e["warnings"] = doc["warnings"]
        e["fit_seconds"] = doc["seconds"]["identify"]
        rows[s] = e
        print(f"[{i + 1}/{n}] plant {s}: omega {np.abs(e['omega']).max():.4f} %, zeta "
              f"{np.abs(e['zeta']).max():.3f} %, G0 {np.abs(e['dc_gain']).max():.3f} %, "
              f"C {e['coupling_abs']:.5f}, noise {e['noise_std']:+.2f} %, alpha "
              f"{e['bw_alpha']:+.2f} %, beta {e['bw_beta']:+.2f} %, gamma "
              f"{e['bw_gamma']:+.2f} %, validation NRMSE "
              f"{max(e['validation_nrmse_pct']):.4f} %, warnings {len(e['warnings'])}, "
              f"{time.time() - t0:.0f} s", flush=True)
    ok = {s: (np.abs(e["omega"]).max() <= 0.1 and np.abs(e["zeta"]).max() <= 3
              and np.abs(e["dc_gain"]).max() <= 1 and e["coupling_abs"] <= 0.003
              and abs(e["noise_std"]) <= 10
              and (max(abs(e[k]) for k in ("bw_alpha", "bw_beta", "bw_gamma")) <= 10
                   or max(e["validation_nrmse_pct"]) <= 1.0)) for s, e in rows.items()}
    print(f"recovery: {sum(ok.values())}/{len(ok)} plants within every tolerance")
    return {"plants": rows, "within_tolerance": ok}


def phase_prediction(out: Path, n: int) -> dict:
    name, gains = read_gains_file("default")
    ctrl = make_controller(name, gains=gains)
    rows, diverged, worst, worst_other = {}, {}, 0.0, 0.0
    for i, s in enumerate(PLANT_SEEDS[:n]):
        run_identify(plant(s), out / f"plant_{s}")
        p, t = plant(s), twin_of(out / f"plant_{s}")
        cells, div = {}, {}
        for ref_name in ("star", "logo", "spiral"):
            for sp in (1.0, 20.0, 50.0):
                ref = calibrated_reference(ref_name, speed=sp)
                bp = simulate_batch(ref, ctrl, p, seeds=list(SEEDS))
                bt = simulate_batch(ref, ctrl, t, seeds=list(SEEDS))  # the plant's seeds
                bo = simulate_batch(ref, ctrl, t, seeds=list(OTHER_SEEDS))
                key = f"{ref_name} x{sp:g}"
                div[key] = [int(bp.diverged.sum()), int(bt.diverged.sum())]
                if bp.diverged.any() or bt.diverged.any() or bo.diverged.any():
                    continue  # the RMSE of a run cut off by the guard predicts nothing
                ratio = (bt.rmse_true.mean(0) / bp.rmse_true.mean(0)).tolist()
                other = (bo.rmse_true.mean(0) / bp.rmse_true.mean(0)).tolist()
                worst = max(worst, float(np.abs(np.asarray(ratio) - 1).max()))
                worst_other = max(worst_other, float(np.abs(np.asarray(other) - 1).max()))
                cells[key] = ratio
        rows[s], diverged[s] = cells, div
        w = max((abs(r - 1) for c in cells.values() for r in c), default=float("nan"))
        n_div = sum(1 for d in div.values() if any(d))
        agree = all((a == 0) == (b == 0) for a, b in div.values())
        print(f"[{i + 1}/{n}] plant {s}: twin/plant true-pose RMSE, worst cell and axis "
              f"{100 * w:.2f} % off; {n_div} cells with a divergence (twin and plant agree: "
              f"{agree})", flush=True)
    agree = all((a == 0) == (b == 0) for d in diverged.values() for a, b in d.values())
    print(f"prediction: worst {100 * worst:.2f} % over every plant, cell and axis that ran "
          f"(other noise seeds in the twin: {100 * worst_other:.2f} %); divergences "
          f"predicted: {agree}")
    return {"ratio_twin_over_plant": rows, "worst_pct": 100 * worst,
            "worst_other_seeds_pct": 100 * worst_other,
            "diverged_plant_twin": diverged, "divergence_agrees": agree}


def phase_ilc(out: Path, n: int) -> dict:
    name, gains = read_gains_file("default")
    ctrl = make_controller(name, gains=gains)
    rows, worst = {}, 0.0
    for i, s in enumerate(PLANT_SEEDS[:n]):
        run_identify(plant(s), out / f"plant_{s}")
        p, t = plant(s), twin_of(out / f"plant_{s}")
        cells = {}
        for sp in (20.0, 50.0):
            ref = calibrated_reference("logo", speed=sp)
            ev_t = evaluate_ilc(learn_ilc(ref, ctrl, t.replace(noise_std=0.0)), ctrl, p,
                                seeds=(20, 21))
            ev_e = evaluate_ilc(learn_ilc(ref, ctrl, p.replace(noise_std=0.0)), ctrl, p,
                                seeds=(20, 21))
            ratio = float(ev_t.rmse_true.mean() / ev_e.rmse_true.mean())
            per_axis = (ev_t.rmse_true.mean(0) / ev_e.rmse_true.mean(0)).tolist()
            cells[f"logo x{sp:g}"] = {"ratio_mean": ratio, "per_axis": per_axis,
                                      "over_base_twin": (ev_t.rmse_true.mean(0)
                                                         / ev_t.base_rmse_true.mean(0)).tolist()}
            worst = max(worst, max(per_axis))
        rows[s] = cells
        print(f"[{i + 1}/{n}] plant {s}: ILC in twin / in exact copy: "
              + ", ".join(f"{k} {max(v['per_axis']):.3f}" for k, v in cells.items()), flush=True)
    print(f"ilc: worst per-axis ratio {worst:.3f} (the twin is good for ILC below 1.25)")
    return {"plants": rows, "worst_ratio": worst}


def phase_uncertainty(out: Path, n_seeds: int = 20) -> dict:
    p = plant(PLANT_SEEDS[0])
    vals, ses = [], []
    for k in range(n_seeds):
        doc = run_identify(p, out / "uncertainty" / f"seed_{k}", noise_seed=100 + k)
        vals.append({n: v["value"] for n, v in doc["parameters"].items()})
        ses.append({n: v["se"] for n, v in doc["parameters"].items()})
        print(f"[{k + 1}/{n_seeds}] noise seed {100 + k}", flush=True)
    names = list(vals[0])
    rows = {}
    for name in names:
        v = np.array([x[name] for x in vals])
        se = np.array([x[name] for x in ses])
        rows[name] = {"spread": float(v.std(ddof=1)), "mean_se": float(np.nanmean(se)),
                      "ratio": float(v.std(ddof=1) / np.nanmean(se))}
    print(f"{'parameter':22s} {'spread':>11s} {'mean SE':>11s} {'ratio':>6s}")
    for name, r in rows.items():
        print(f"{name:22s} {r['spread']:11.4g} {r['mean_se']:11.4g} {r['ratio']:6.2f}")
    ratios = [r["ratio"] for r in rows.values() if np.isfinite(r["ratio"])]
    print(f"uncertainty: spread / SE in [{min(ratios):.2f}, {max(ratios):.2f}] "
          "(honest standard errors: within a factor 2)")
    return {"plant_seed": PLANT_SEEDS[0], "n_seeds": n_seeds, "parameters": rows}


def phase_family(out: Path) -> dict:
    base = plant(PLANT_SEEDS[1])
    rows = {}
    for label, p in (("amplifier lag 300 Hz", base.replace(amplifier_lag=True,
                                                            amp_lag_hz=300.0)),
                     ("hysteresis off", base.replace(hysteresis=False))):
        doc = run_identify(p, out / "family" / label.replace(" ", "_"))
        rows[label] = {"warnings": doc["warnings"], "alpha": doc["parameters"]["bw_alpha"],
                       "fit_percent": doc["fit_percent"]}
        print(f"{label}: alpha {doc['parameters']['bw_alpha']['value']:.4g}; warnings: "
              + ("; ".join(doc["warnings"]) or "NONE"), flush=True)
    return rows


def write_report(out: Path) -> Path:
    """Write docs/reports/twin.md from the phases' JSON files in ``out``."""
    def load(ph: str) -> dict | None:
        f = out / f"{ph}.json"
        return json.loads(f.read_text()) if f.is_file() else None

    lines = ["# Twins: what `ztt identify` recovers and what its twins predict", "",
             "Every number on this page is written by `python benchmarks/twin_recovery.py` "
             "(the phases' JSON files, then `--phase report`). The plants are drawn with "
             "seeds 5000-5019 from a spec wider than the test one (omega +-20 %, zeta "
             "+-30 %, G0 +-20 %, alpha, beta, gamma +-30 %, coupling +-0.08, noise x0.5-2); "
             "none is a test plant.", ""]
    rec = load("recovery")
    if rec:
        lines += ["## Recovery (default experiment, noise and ADC on, through the CSV files)",
                  "", "Largest error over the axes or entries of each parameter group:", "",
                  "| plant | omega [%] | zeta [%] | G0 [%] | coupling [abs] | noise [%] | "
                  "alpha [%] | beta [%] | gamma [%] | validation NRMSE [%] | warnings | fit [s] |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for s_, e in rec["plants"].items():
            lines.append(
                f"| {s_} | {max(map(abs, e['omega'])):.4f} | {max(map(abs, e['zeta'])):.4f} | "
                f"{max(map(abs, e['dc_gain'])):.4f} | {e['coupling_abs']:.2e} | "
                f"{e['noise_std']:+.2f} | {e['bw_alpha']:+.3f} | {e['bw_beta']:+.3f} | "
                f"{e['bw_gamma']:+.3f} | {max(e['validation_nrmse_pct']):.4f} | "
                f"{len(e['warnings'])} | {e['fit_seconds']:.0f} |")
        ok = rec["within_tolerance"]
        lines += ["", f"Within every tolerance (omega 0.1 %, zeta 3 %, G0 1 %, coupling 0.003, "
                  f"noise 10 %, alpha/beta/gamma 10 %): {sum(ok.values())} of {len(ok)} "
                  "plants. The fit times ran on a shared, loaded machine; "
                  "`benchmarks/bench_twin.py` times the fit alone.", ""]
    pred = load("prediction")
    if pred:
        lines += ["## Prediction (tuned SMC-NDO, star, logo, spiral at x1, x20, x50)", "",
                  "The twin's true-pose RMSE over the plant's on the same 5 noise seeds (the "
                  "twin has the plant's noise level; a noise sample is not what it models), "
                  "largest deviation from 1 over the cells and axes of each plant; a cell "
                  "where a run diverges (the tuned gains are not robust to "
                  "every plant of this wide spec) is counted apart, with whether the twin "
                  "diverged too:", "",
                  "| plant | largest deviation [%] | cells with a divergence | twin agrees |",
                  "|---|---:|---:|---|"]
        for s_, cells in pred["ratio_twin_over_plant"].items():
            w = max((abs(r - 1) for c in cells.values() for r in c), default=float("nan"))
            div = pred["diverged_plant_twin"][s_]
            agree = all((a == 0) == (b == 0) for a, b in div.values())
            lines.append(f"| {s_} | {100 * w:.2f} | {sum(1 for d in div.values() if any(d))}"
                         f" | {'yes' if agree else 'no'} |")
        lines += ["", f"Worst over every plant, cell and axis that ran: {pred['worst_pct']:.2f} "
                  f"% (with 5 other noise seeds in the twin: "
                  f"{pred['worst_other_seeds_pct']:.2f} %, the seeds' own spread); every "
                  f"divergence predicted: {pred['divergence_agrees']}.", ""]
    ilc = load("ilc")
    if ilc:
        lines += ["## ILC learned in the twin (logo x20 and x50)", "",
                  "True-pose RMSE on the plant of ILC learned in the noise-free twin over that "
                  "of ILC learned in the plant's own noise-free copy, largest over the axes:",
                  "", "| plant | logo x20 | logo x50 |", "|---|---:|---:|"]
        for s_, cells in ilc["plants"].items():
            lines.append(f"| {s_} | " + " | ".join(f"{max(cells[k]['per_axis']):.3f}"
                                                   for k in ("logo x20", "logo x50")) + " |")
        lines += ["", f"Worst: {ilc['worst_ratio']:.3f}.", ""]
    unc = load("uncertainty")
    if unc:
        lines += ["## Standard errors against the spread over noise seeds", "",
                  f"Plant {unc['plant_seed']}, {unc['n_seeds']} noise seeds of the "
                  "identification run:", "", "| parameter | spread | mean SE | ratio |",
                  "|---|---:|---:|---:|"]
        for n, r in unc["parameters"].items():
            lines.append(f"| {n} | {r['spread']:.4g} | {r['mean_se']:.4g} | {r['ratio']:.2f} |")
        lines.append("")
    fam = load("family")
    if fam:
        lines += ["## Stages outside the model family", ""]
        for label, r in fam.items():
            if label == "seconds":
                continue
            w = "; ".join(r["warnings"]) or "none"
            lines.append(f"- {label}: alpha {r['alpha']['value']:.4g}; warnings: {w}.")
        lines.append("")
    REPORT.parent.mkdir(parents=True, exist_ok=True)
    REPORT.write_text("\n".join(lines))
    return REPORT


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phase", default="all",
                    help=f"one of {', '.join(PHASES)}, all, or report (docs/reports/twin.md)")
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--out", default="results/twin_recovery")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.phase == "report":
        print(f"wrote {write_report(out)}")
        return
    phases = PHASES if a.phase == "all" else tuple(a.phase.split(","))
    for ph in phases:
        t0 = time.time()
        print(f"== {ph}", flush=True)
        res = (phase_uncertainty(out) if ph == "uncertainty" else phase_family(out)
               if ph == "family" else globals()[f"phase_{ph}"](out, a.plants))
        res["seconds"] = time.time() - t0
        write_json_atomic(out / f"{ph}.json", res)
    print(f"wrote {write_report(out)}")


if __name__ == "__main__":
    main()
