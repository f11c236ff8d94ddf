"""Outputs of a study: ``gains.json``, ``study.md``, ``trials.csv``, Pareto front, figures.

``gains.json`` holds a top-level ``"gains"`` object keyed by controller (what
``ztt bench --gains`` reads) and a ``"study"`` object with the metadata
(sampler, seeds, training and validation sets, the paper's score, the best
training and validation scores).
"""

from __future__ import annotations

import csv
import io
import warnings
from pathlib import Path
from typing import Any

from tuning.samplers import is_feasible
from tuning.storage import WORKER_ATTR
from ztt_env.files import write_json_atomic, write_text_atomic
from ztt_env.paper import AXES

__all__ = ["write_study_outputs", "summary_table", "pareto_table"]


def _fmt(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return ", ".join(_fmt(x) for x in v)
    return f"{float(v):.4g}"


def summary_table(meta: dict[str, Any]) -> str:
    """Markdown summary: scores, then the chosen gains beside the paper's per axis."""
    s = meta["scores"]
    lines = [
        f"# Tuning study `{meta['study_name']}` ({meta['controller']})", "",
        f"Sampler {meta['sampler']} (seed {meta['seed']}), {meta['n_trials_counted']} trials "
        f"({meta['n_complete']} complete, {meta['n_infeasible']} infeasible, "
        f"{meta['n_pruned']} pruned); storage {meta['storage']}.",
        f"Training: {meta['training']['n_references']} random curves × "
        f"{meta['training']['n_plants']} plants; validation: "
        f"{meta['validation']['n_references']} curves × {meta['validation']['n_plants']} "
        "other plants. Score = docs/model.md §7 (true-pose "
        "RMSE over SMC-NDO with the paper's gains, mean over axes; 1 = the paper's SMC-NDO, "
        "lower is better).",
        "", "| | training score | validation score |", "|---|---:|---:|",
        f"| paper's gains (trial 0) | {s['paper_train']:.4f} | {s['paper_validation']:.4f} |",
        f"| best training trial (#{s['best_train_trial']}) | {s['best_train']:.4f} | "
        f"{s['best_train_validation']:.4f} |",
        f"| **chosen on validation (#{meta['chosen_trial']})** | {s['chosen_train']:.4f} | "
        f"**{s['chosen_validation']:.4f}** |", "",
        *(["**The chosen trial is the paper's own gains**: no tuned candidate was feasible on "
           "every validation run and within the band limit.", ""]
          if any(c["paper"] and c["number"] == meta["chosen_trial"]
                 for c in meta["candidates"]) else []),
        "| gain | " + " | ".join(f"paper {a}" for a in AXES) + " | "
        + " | ".join(f"tuned {a}" for a in AXES) + " |",
        "|---|" + "---:|" * 6,
    ]
    paper, tuned = meta["paper_gains"], meta["gains"]
    for name in paper:
        p = paper[name] if isinstance(paper[name], list) else [paper[name]] * 3
        t = tuned[name] if isinstance(tuned[name], list) else [tuned[name]] * 3
        lines.append(f"| {name} | " + " | ".join(_fmt(x) for x in p) + " | "
                     + " | ".join(_fmt(x) for x in t) + " |")
    limit = meta.get("band_limit")
    lines += ["", "Re-scored candidates (worst band and axis: the largest mean ratio to the "
              "paper's over one validation band's curves on one axis"
              + (f"; admissible up to {limit:g}" if limit is not None else "") + "):", "",
              "| trial | training | validation | feasible on validation | worst band and axis |",
              "|---:|---:|---:|---|---|"]
    for c in meta["candidates"]:
        tag = " (paper)" if c["paper"] else ""
        if c.get("stopped"):  # provably not the choice: re-scoring stopped early
            lines.append(f"| {c['number']}{tag} | {c['train_score']:.4f} | "
                         f"≥ {c['validation_lower_bound']:.4f} | "
                         f"{c['validation_reason']} | |")
            continue
        worst = c.get("worst_band_axis")
        where = ("" if worst is None else f"{worst:.3f} ({c['worst_band_axis_at']})"
                 + ("" if c.get("within_band_limit", True) else ", above the limit"))
        lines.append(f"| {c['number']}{tag} | {c['train_score']:.4f} | "
                     f"{c['validation_score']:.4f} | "
                     f"{'yes' if c['validation_feasible'] else c['validation_reason']} | "
                     f"{where} |")
    if meta.get("pareto"):
        lines += ["", pareto_table(meta["pareto"], meta.get("multi_objective") or "")]
    return "\n".join(lines) + "\n"


def pareto_table(front: list[dict[str, Any]], second: str) -> str:
    """Markdown table of the Pareto front (score vs the second objective)."""
    lines = [f"Pareto front (score vs {second} relative to the paper's):", "",
             f"| trial | score | {second} |", "|---:|---:|---:|"]
    for p in front:
        lines.append(f"| {p['number']} | {p['values'][0]:.4f} | {p['values'][1]:.4f} |")
    return "\n".join(lines)


def _trials_csv(study: Any, path: Path) -> None:
    trials = study.get_trials(deepcopy=False)
    names = sorted({k for t in trials for k in t.params})
    fh = io.StringIO(newline="")
    w = csv.writer(fh)
    w.writerow(["number", "state", "values", "feasible", "reason", "worker", *names])
    for t in trials:
        owner = t.user_attrs.get(WORKER_ATTR)
        w.writerow([t.number, t.state.name,
                    ";".join(f"{v:.6g}" for v in (t.values or [])),
                    all(c <= 0 for c in t.constraints.values()),
                    (t.user_attrs.get("reason") or {}).get("why", ""),
                    owner.get("index", "") if isinstance(owner, dict) else "",
                    *[t.params.get(n, "") for n in names]])
    write_text_atomic(path, fh.getvalue())


#: Feasible scores above this quantile of them are off the history figure's scale
#: (above its top): the scale shows where the best ones are.
HISTORY_TOP_QUANTILE = 0.9


def _history(study: Any, plt: Any, chosen: int | None = None,
             paper_chosen: bool = False) -> Any:
    """Draw the optimisation history on a log scale set by the feasible trials.

    Feasible complete trials are dots, the best so far a line, the trial
    chosen on validation a ringed star; infeasible trials (scored ~1000, a
    diverged run), trials stopped early by the pruner (no score) and feasible
    ones above the :data:`HISTORY_TOP_QUANTILE` of the feasible scores are
    marked at the top edge, so that they do not set the range and the best
    value is visible.
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # as in _figures
    from optuna.trial import TrialState  # the tune extra, as in _figures

    done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if t.values]
    good = [t for t in done if is_feasible(t)]
    if not good:
        raise ValueError("no feasible trial to draw")
    n = [t.number for t in good]
    v = [t.values[0] for t in good]
    lo = min(x for x in v if x > 0) if any(x > 0 for x in v) else 1e-3
    top = float(sorted(v)[int(HISTORY_TOP_QUANTILE * (len(v) - 1))])
    hi = max(top, lo * 10) * 1.5
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.scatter(n, v, s=12, color="tab:blue", label="feasible trial", zorder=3)
    order = sorted(range(len(n)), key=n.__getitem__)
    best, runs = [], float("inf")
    for i in order:
        runs = min(runs, v[i])
        best.append(runs)
    ax.step([n[i] for i in order], best, where="post", color="tab:red", lw=1.2,
            label=f"best so far ({min(v):.4g}, trial {n[v.index(min(v))]})")
    if chosen is not None and chosen in n:
        y = v[n.index(chosen)]
        ax.scatter([chosen], [y], marker="*", s=220, color="gold", edgecolors="black",
                   linewidths=0.8, zorder=5,
                   label=f"chosen on validation (trial {chosen}"
                         + (", the paper's gains)" if paper_chosen else ")"))
    pruned = [t.number for t in study.get_trials(deepcopy=False, states=(TrialState.PRUNED,))]
    off = [t.number for t in done if not is_feasible(t)]
    above = [x for x, y in zip(n, v, strict=True) if y > hi]
    edge = ax.get_xaxis_transform()  # x in data, y in axes units: the top edge
    if off:
        ax.scatter(off, [0.985] * len(off), marker="x", s=14, color="0.5", transform=edge,
                   clip_on=False, label=f"infeasible ({len(off)}, off the scale)")
    if above:
        ax.scatter(above, [0.985] * len(above), marker="^", s=14, color="tab:blue",
                   transform=edge, clip_on=False, label=f"above the scale ({len(above)})")
    if pruned:
        ax.scatter(pruned, [0.96] * len(pruned), marker="|", s=14, color="tab:orange",
                   transform=edge, clip_on=False,
                   label=f"stopped early ({len(pruned)}, provably not among the best)")
    ax.set_yscale("log")
    ax.set_ylim(lo / 1.5, hi)
    ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))  # 0.5, not 5×10⁻¹
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("trial")
    ax.set_ylabel("training score (log scale; lower is better)")
    ax.set_title(f"optimisation history: {len(done)} complete trials, {len(good)} feasible",
                 fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3,
              frameon=False)  # below the axes, clear of the trials
    ax.figure.subplots_adjust(bottom=0.22)
    return ax


def _figures(study: Any, out: Path, multi: bool, chosen: int | None = None,
             paper_chosen: bool = False) -> list[Path]:
    # matplotlib (slow to import) and optuna (the tune extra) load only when figures are drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as ovm

    files = []
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    plots = []
    if multi:
        plots.append(("pareto_front.png", lambda: ovm.plot_pareto_front(
            study, target_names=["score", "second objective"])))
        plots.append(("history.png", lambda: _history(study, plt, chosen, paper_chosen)))
    else:
        plots.append(("history.png", lambda: _history(study, plt, chosen, paper_chosen)))
        plots.append(("importances.png", lambda: ovm.plot_param_importances(study)))
    for name, fn in plots:
        try:
            ax = fn()
            fig = ax.figure if hasattr(ax, "figure") else plt.gcf()
            fig.set_size_inches(8, 5)
            fig.tight_layout()
            fig.savefig(out / name, dpi=100)
            plt.close(fig)
            files.append(out / name)
        except (ValueError, RuntimeError, ZeroDivisionError) as exc:  # too few trials
            warnings.warn(f"figure {name} skipped: {exc}", stacklevel=2)
            plt.close("all")
    return files


def write_study_outputs(out_dir: str | Path, study: Any, meta: dict[str, Any],
                        figures: bool = True) -> list[Path]:
    """Write ``gains.json``, ``study.md``, ``trials.csv`` (and ``pareto.json``, figures).

    Parameters
    ----------
    out_dir : str or Path
    study : optuna.Study
    meta : dict
        Metadata (see :mod:`ztt.tune_command`); ``meta["gains"]`` the chosen gains.
    figures : bool
        Also write the PNG figures.

    Returns
    -------
    list of Path
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "gains.json", {"gains": {meta["controller"]: meta["gains"]},
                                           "study": meta})
    write_text_atomic(out / "study.md", summary_table(meta))
    _trials_csv(study, out / "trials.csv")
    files = [out / "gains.json", out / "study.md", out / "trials.csv"]
    if meta.get("pareto"):
        write_json_atomic(out / "pareto.json", meta["pareto"])
        files.append(out / "pareto.json")
    if figures:
        chosen = meta.get("chosen_trial")
        paper = any(c["paper"] and c["number"] == chosen for c in meta.get("candidates", []))
        files += _figures(study, out, bool(meta.get("multi_objective")), chosen, paper)
    return files
