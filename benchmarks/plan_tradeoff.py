"""The trade-off a loop for a plan faces: noise-driven error against mismatch error.

With a plan doing the tracking, a slower loop should pass less of the sensor's noise to
the stage, but corrects less of what the plan gets wrong because the twin is not the
stage. This measures both as the tuned SMC-NDO's bandwidth is scaled by a factor ``s``: the
surface's time scale, the switching gains and the observer scaled together (``λp·s``,
``λi·s²``, ``λd``, ``a1·s``, ``a2·s``, ``l·s``: the loop's linear dynamics at ``s`` times
the frequencies, the law's cancellation of the nominal model unchanged).

On ``random`` curves of the validation split in the very slow, slow and medium bands
(the content of star and spiral at ×1 and ×5, :data:`ztt_env.protocol.SPEED_BANDS`), on
three validation plants (:func:`tuning.objective.validation_plant_seed`), per ``s``:

- **noise-driven**: the plan learned in the plant's exact noise-free copy, played on the
  plant with its sensor noise: what is left with a perfect twin;
- **mismatch**: the plan learned in the plant's identified twin (the scoreboard's twin
  entry's fit, cached), played on the plant without sensor noise: what the twin's error
  leaves;
- **total**: the twin's plan on the plant with its sensor noise (the twin entry's case);

each as the true-pose RMSE over the tuned loop alone on the same run (with noise),
mean over runs and axes, per band; the plans use :data:`baselines.plan.PLAN_DESIGN`.
``benchmarks/twin_cells.py --gains`` asks of a loop for the plan at most 0.67 of the
tuned base on star and spiral at ×1 and ×5 (``LOWNOISE_MAX``). Nothing of the test set
enters.

Run: ``python benchmarks/plan_tradeoff.py [--out results/plan_tradeoff.json]
[--report-only]`` (about 7 min on one core); writes docs/reports/plan-tradeoff.md and
docs/figures/plan_tradeoff.png.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from baselines import SMCNDOGains, make_controller
from baselines.gains_file import read_gains_file
from baselines.ilc import ILCDesign
from baselines.plan import PLAN_DESIGN, plan_feedforwards, run_planned
from tuning.objective import reference_set, validation_plant_seed
from ztt.scoreboard.twin_entry import twin_of
from ztt_env.files import write_json_atomic, write_text_atomic
from ztt_env.protocol import SPEED_BANDS
from ztt_env.score import run_ratios, score

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from twin_cells import LOWNOISE_MAX  # noqa: E402

REPORT = ROOT / "docs" / "reports" / "plan-tradeoff.md"
FIGURE = ROOT / "docs" / "figures" / "plan_tradeoff.png"
SCALES = (2.0, 1.4, 1.0, 0.7, 0.5, 0.35, 0.25)
BANDS = tuple(b for b in SPEED_BANDS if b.name in ("very_slow", "slow", "medium"))
PER_BAND, N_PLANTS, DURATION_S = 2, 3, 2.0
TARGET = LOWNOISE_MAX
KINDS = ("noise-driven", "mismatch", "total")


def scaled(g: SMCNDOGains, s: float) -> SMCNDOGains:
    """Return the gains with the loop's bandwidth scaled by ``s`` (the module docstring)."""
    def mul(v: tuple[float, ...], k: float) -> list[float]:
        return [x * k for x in v]
    return SMCNDOGains(lambda_p=mul(g.lambda_p, s), lambda_i=mul(g.lambda_i, s * s),
                       lambda_d=list(g.lambda_d), a1=mul(g.a1, s), a2=mul(g.a2, s),
                       l=mul(g.l, s))


def measure(s: float, gains: SMCNDOGains, rs: Any, twins: list, base_rmse: np.ndarray
            ) -> dict[str, Any]:
    """Every kind's ratios at bandwidth factor ``s`` (the module docstring)."""
    loop = make_controller("smc_ndo", scaled(gains, s))
    plants = rs.plants
    quiet = [p.replace(sensor_noise=False, quantization=False) for p in plants]
    n_r, n_p = len(rs.references), len(plants)
    rt = {k: np.zeros((n_r, n_p, 3)) for k in (*KINDS, "loop alone")}
    for i, ref in enumerate(rs.references):
        plans = plan_feedforwards(ref, loop, quiet + twins)
        for j, p in enumerate(plants):
            seed = int(rs.noise_seeds[i, j])
            exact, twin = plans[j], plans[n_p + j]
            for kind, plant, plan in (("noise-driven", p, exact), ("mismatch", quiet[j], twin),
                                      ("total", p, twin), ("loop alone", p, None)):
                res = run_planned(ref, loop, plant, None if plan is None else plan.offset,
                                  None if plan is None else plan.effort, seed=seed)
                rt[kind][i, j] = np.inf if res.diverged else res.metrics.rmse_true
    names = [b.name for b in BANDS]
    out: dict[str, Any] = {"scale": s}
    for kind, v in rt.items():
        ratios = run_ratios(v, base_rmse)
        out[kind] = {"score": score(ratios),
                     "bands": {b: score(ratios[k::len(names)]) for k, b in enumerate(names)}}
    return out


def report(rows: list[dict[str, Any]], design: dict[str, Any]) -> str:
    """The report's text (docs/reports/plan-tradeoff.md); ``design`` the plans' changes."""
    names = [b.name for b in BANDS]
    lines = ["# The loop for a plan: noise-driven against mismatch error", "",
             "Written by `python benchmarks/plan_tradeoff.py` (its docstring has the method)."
             " Validation curves of the very slow, slow and medium bands, three validation "
             "plants; true-pose RMSE over the tuned SMC-NDO alone on the same run, mean "
             "over runs and axes. `s`: the loop's bandwidth over the tuned loop's. The "
             f"plans' design: {design}.", "",
             "| s | " + " | ".join(f"{k} ({b})" for k in KINDS for b in names)
             + " | loop alone (all bands) |",
             "|---:|" + "---:|" * (len(KINDS) * len(names) + 1)]
    for r in rows:
        lines.append(f"| {r['scale']:g} | " + " | ".join(
            f"{r[k]['bands'][b]:.3f}" for k in KINDS for b in names)
            + f" | {r['loop alone']['score']:.3f} |")
    best = min(rows, key=lambda r: r["total"]["score"])
    worst_band = max(best["total"]["bands"].values())
    noise = min(rows, key=lambda r: r["noise-driven"]["score"])
    lines += ["", f"Lowest total: s = {best['scale']:g}, mean {best['total']['score']:.3f}, "
              f"worst band {worst_band:.3f} (`twin_cells.py --gains` asks at most {TARGET} "
              "on every cell of star and spiral at ×1 and ×5). Lowest noise-driven error: s = "
              f"{noise['scale']:g}. inf: a run diverged.", ""]
    return "\n".join(lines)


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    """Per band, each kind's ratio against the bandwidth factor, and the target."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [b.name for b in BANDS]
    fig, axes = plt.subplots(1, len(names), figsize=(4.3 * len(names), 3.6), squeeze=False)
    rows = [r for r in rows if np.isfinite(r["total"]["score"])]  # a diverged loop: no point
    sc = [r["scale"] for r in rows]
    for ax, b in zip(axes[0], names, strict=True):
        for k, style in zip(KINDS, ("o-", "s-", "^--"), strict=True):
            ax.plot(sc, [r[k]["bands"][b] for r in rows], style, ms=4, label=k)
        ax.axhline(TARGET, color="C3", lw=0.8, ls="--", label=f"target {TARGET}")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(sc, [f"{s:g}" for s in sc])
        ax.minorticks_off()
        ax.invert_xaxis()
        ax.set_xlabel("loop bandwidth / tuned loop's")
        ax.set_title(f"{b} band")
    axes[0][0].set_ylabel("true RMSE over the tuned loop alone")
    axes[0][0].legend(fontsize=8)
    fig.suptitle("A plan over SMC-NDO at a scaled bandwidth: noise-driven and mismatch error")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _design_changes() -> dict[str, Any]:
    """The plans' design: its fields that differ from the ILC's default."""
    default = ILCDesign().to_dict()
    return {k: v for k, v in PLAN_DESIGN.to_dict().items() if default[k] != v}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/plan_tradeoff.json")
    ap.add_argument("--report-only", action="store_true",
                    help="write the report and figure from --out's JSON, running nothing")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.report_only:
        doc = json.loads(out.read_text())
        rows, design = doc["rows"], doc["design"]
        write_text_atomic(REPORT, report(rows, design))
        figure(rows, FIGURE)
        print(report(rows, design))
        return 0
    name, g = read_gains_file("default")
    gains = g if isinstance(g, SMCNDOGains) else SMCNDOGains.from_dict(g)
    rs = reference_set("validation", PER_BAND * len(BANDS), N_PLANTS,
                       plant_seed=validation_plant_seed(0), bands=BANDS, duration=DURATION_S)
    print(f"plan_tradeoff: {len(SCALES)} bandwidths x {len(rs.references)} validation curves "
          f"x {len(rs.plants)} validation plants, 2 plans each (about 7 min on one core)",
          flush=True)
    twins = [twin_of(p) for p in rs.plants]
    base = make_controller(name, gains)
    base_rmse = np.array([[run_planned(r, base, p, None, None, seed=int(rs.noise_seeds[i, j]))
                           .metrics.rmse_true for j, p in enumerate(rs.plants)]
                          for i, r in enumerate(rs.references)])
    rows, t0 = [], time.perf_counter()
    for k, s in enumerate(SCALES):
        rows.append(measure(s, gains, rs, twins, base_rmse))
        r = rows[-1]
        print(f"  [{k + 1}/{len(SCALES)}] s={s:g}: " + ", ".join(
            f"{kind} {r[kind]['score']:.3f}" for kind in (*KINDS, "loop alone"))
            + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    design = _design_changes()
    write_json_atomic(out, {"rows": rows, "scales": list(SCALES), "design": design,
                            "bands": [b.name for b in BANDS], "target": TARGET})
    write_text_atomic(REPORT, report(rows, design))
    figure(rows, FIGURE)
    print(report(rows, design))
    print(f"wrote {out}, {REPORT.relative_to(ROOT)}, {FIGURE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
