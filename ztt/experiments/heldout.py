"""Held-out comparison of the paper's gains and tuned gains on the test protocol.

docs/model.md §7's test set, reported only (never used to choose): star,
logo and spiral as calibrated, at ×1 and ×5, on the nominal plant (noise
seeds 0–4, averaged) and on the 20 randomised test plants (mean and worst).
Per axis: true- and measured-pose RMSE, saturated samples and divergence,
for the paper's gains and for the tuned ones, and the reduction of the
true-pose RMSE. Written as ``compare.json``, ``compare.md`` and
``compare.png``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines import make_controller
from baselines.evaluate import evaluate
from ztt.experiments.files import write_text_atomic
from ztt_env.calibration import calibrated_reference, load_calibration
from ztt_env.paper import AXES
from ztt_env.params import StageParams
from ztt_env.protocol import TEST_NOISE_SEEDS, TEST_REFERENCES, TEST_SPEEDS, test_plants

__all__ = ["run_heldout", "heldout_markdown", "write_heldout", "ACCEPT_REDUCTION"]

#: Reduction of the true-pose RMSE asked of tuned gains on every axis (issue 10).
ACCEPT_REDUCTION = 0.30
_UNIT = 1e6  # SI -> µm / µrad


def _axes(v: np.ndarray) -> dict[str, float]:
    return {a: float(x) * _UNIT for a, x in zip(AXES, v, strict=True)}


def _block(ev: Any, g: int, cols: slice, stat: str) -> dict[str, Any]:
    """Metrics of gain set ``g`` over the plant columns ``cols`` (mean or worst)."""
    rt = ev.rmse_true[g, 0, cols]
    rm = ev.rmse_measured[g, 0, cols]
    out: dict[str, Any] = {
        "rmse_true_mean": _axes(rt.mean(axis=0)), "rmse_measured_mean": _axes(rm.mean(axis=0)),
        "saturation_count": int(ev.saturation_count[g, 0, cols].sum()),
        "probe_out_count": int(ev.probe_out_count[g, 0, cols].sum()),
        "diverged_runs": int(np.count_nonzero(ev.diverged[g, 0, cols])),
        "n_runs": int(rt.shape[0]),
    }
    if stat == "worst":
        out["rmse_true_worst"] = _axes(rt.max(axis=0))
        out["rmse_measured_worst"] = _axes(rm.max(axis=0))
    return out


def _reduction(paper: dict[str, float], tuned: dict[str, float]) -> dict[str, float]:
    return {a: 1.0 - tuned[a] / paper[a] for a in AXES}


def run_heldout(controller: str, tuned: dict[str, Any], *,
                references: Sequence[str] = TEST_REFERENCES,
                speeds: Sequence[float] = TEST_SPEEDS,
                noise_seeds: Sequence[int] = TEST_NOISE_SEEDS,
                plants: Sequence[StageParams] | None = None,
                calibration: str | Path | None = None, time_scale: float = 1.0,
                log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the paper's and the tuned gains of ``controller`` on the test protocol.

    Parameters
    ----------
    controller : {"pid", "smc", "smc_ndo"}
    tuned : dict
        Tuned gains (the ``gains.json`` entry of the controller).
    references, speeds, noise_seeds :
        Test references, speed factors and nominal-plant noise seeds
        (default docs/model.md §7's).
    plants : sequence of StageParams, optional
        Randomised test plants (default :func:`ztt_env.protocol.test_plants`),
        each run with noise seed 0.
    calibration : path, optional
        Calibration file (default the packaged one, read now).
    time_scale : float
        Shorten the references (a smoke run; numbers not comparable).
    log : callable

    Returns
    -------
    dict
        JSON-serialisable: per ``"<ref> x<k>"`` the blocks ``nominal`` and
        ``plants`` for ``paper`` and ``tuned``, the reductions, and an
        ``acceptance`` summary.
    """
    cal = load_calibration(calibration)
    nominal = StageParams()
    tplants = list(test_plants()) if plants is None else list(plants)
    ctrls = [make_controller(controller, None, dt=nominal.dt),
             make_controller(controller, tuned, dt=nominal.dt)]
    plist = [nominal] * len(noise_seeds) + tplants
    seeds = np.array(list(noise_seeds) + [0] * len(tplants), dtype=np.int64)
    nom, pl = slice(0, len(noise_seeds)), slice(len(noise_seeds), len(plist))
    rows: dict[str, Any] = {}
    ok = True
    worst_red = np.inf
    for name in references:
        for k in speeds:
            ref = calibrated_reference(name, cal, speed=float(k), time_scale=time_scale)
            log(f"held-out: {name} x{k:g} ({ref.duration:.1f} s, {len(plist)} runs x 2 gain "
                "sets)")
            ev = evaluate(ctrls, [ref], plist, seeds)
            entry: dict[str, Any] = {"reference": name, "speed": float(k),
                                     "duration_s": float(ref.duration)}
            for g, label in enumerate(("paper", "tuned")):
                entry[label] = {"nominal": _block(ev, g, nom, "mean"),
                                "plants": _block(ev, g, pl, "worst") if tplants else None}
            red = {"nominal": _reduction(entry["paper"]["nominal"]["rmse_true_mean"],
                                         entry["tuned"]["nominal"]["rmse_true_mean"])}
            if tplants:
                red["plants_mean"] = _reduction(entry["paper"]["plants"]["rmse_true_mean"],
                                                entry["tuned"]["plants"]["rmse_true_mean"])
            entry["reduction_true"] = red
            t = entry["tuned"]
            clean = all(b is not None and b["saturation_count"] == 0
                        and b["diverged_runs"] == 0 for b in (t["nominal"], t["plants"])
                        if b is not None)
            lo = min(min(r.values()) for r in red.values())
            worst_red = min(worst_red, lo)
            entry["meets_target"] = bool(clean and lo >= ACCEPT_REDUCTION)
            ok = ok and entry["meets_target"]
            rows[f"{name} x{k:g}"] = entry
    return {"controller": controller, "tuned_gains": tuned,
            "calibration_id": cal.get("calibration_id"), "time_scale": time_scale,
            "noise_seeds": list(map(int, noise_seeds)), "n_test_plants": len(tplants),
            "rows": rows,
            "acceptance": {"target_reduction": ACCEPT_REDUCTION, "all_met": bool(ok),
                           "worst_reduction": float(worst_red)}}


def heldout_markdown(data: dict[str, Any]) -> str:
    """Return the side-by-side tables (true-pose RMSE, measured-pose RMSE) as Markdown."""
    lines = [f"# Paper gains vs tuned gains ({data['controller']}), held-out test set", "",
             f"Calibration {data['calibration_id']}; nominal plant: mean over noise seeds "
             f"{data['noise_seeds']}; randomised: {data['n_test_plants']} test plants (mean, "
             "worst). RMSE in µm (Z) and µrad (θx, θy); Δ = RMSE reduction of the tuned gains.",
             ""]
    for kind in ("true", "measured"):
        lines += [f"## {kind}-pose RMSE", "",
                  "| reference | plant | " + " | ".join(
                      f"{a} paper | {a} tuned | {a} Δ" for a in AXES)
                  + " | sat. paper/tuned | diverged paper/tuned |",
                  "|---|---|" + "---:|" * 11]
        for key, e in data["rows"].items():
            for plant, stat in (("nominal", "mean"), ("plants", "mean"), ("plants", "worst")):
                p, t = e["paper"][plant], e["tuned"][plant]
                if p is None:
                    continue
                pv, tv = p[f"rmse_{kind}_{stat}"], t[f"rmse_{kind}_{stat}"]
                cells = [f"{pv[a]:.4g} | {tv[a]:.4g} | {100 * (1 - tv[a] / pv[a]):+.0f} %"
                         for a in AXES]
                label = ("nominal" if plant == "nominal"
                         else f"{data['n_test_plants']} plants {stat}")
                lines.append(f"| {key} | {label} | " + " | ".join(cells)
                             + f" | {p['saturation_count']}/{t['saturation_count']} | "
                             f"{p['diverged_runs']}/{t['diverged_runs']} |")
        lines.append("")
    acc = data["acceptance"]
    lines.append(f"Target: ≥ {100 * acc['target_reduction']:.0f} % lower true-pose RMSE on every "
                 "axis, nominal and test-plant mean, no saturation or divergence: "
                 f"{'met' if acc['all_met'] else 'NOT met'} (worst reduction "
                 f"{100 * acc['worst_reduction']:.1f} %).")
    return "\n".join(lines) + "\n"


def _figure(data: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(data["rows"])
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for ax, plant in zip(axs, ("nominal", "plants_mean"), strict=True):
        width = 0.8 / 3
        for i, a in enumerate(AXES):
            vals = [100 * data["rows"][k]["reduction_true"].get(plant, {}).get(a, np.nan)
                    for k in keys]
            ax.bar(np.arange(len(keys)) + (i - 1) * width, vals, width, label=a)
        ax.axhline(100 * data["acceptance"]["target_reduction"], color="k", ls="--", lw=1)
        ax.set_xticks(np.arange(len(keys)), keys, rotation=30)
        ax.set_title("nominal plant" if plant == "nominal" else "mean of the test plants")
        ax.set_ylabel("true-pose RMSE reduction [%]")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_heldout(data: dict[str, Any], out_dir: str | Path, figure: bool = True) -> list[Path]:
    """Write ``compare.json``, ``compare.md`` (and ``compare.png``) under ``out_dir``."""
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "compare.json", json.dumps(data, indent=2) + "\n")
    write_text_atomic(out / "compare.md", heldout_markdown(data))
    files = [out / "compare.json", out / "compare.md"]
    if figure:
        _figure(data, out / "compare.png")
        files.append(out / "compare.png")
    return files
