"""The scoreboard's outputs: ``scoreboard.md``, the terminal tables and the files."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ztt.experiments.ilc_figure import write_ilc_figures
from ztt.experiments.scoreboard_figure import write_figure
from ztt.scoreboard.config import PLANT_SETS, ScoreboardConfig
from ztt.scoreboard.runs import run_scoreboard
from ztt_env.console import log_stderr
from ztt_env.files import write_text_atomic
from ztt_env.paper import AXES

#: The line under each terminal table: what a ratio is.
_RATIO_LEGEND = ("Ratio: true-pose RMSE over that of SMC-NDO with the paper's gains on the same "
                 "run, mean over the runs (1.0 = the paper's SMC-NDO; lower is better).")


def _f(x: float | None, nd: int = 4) -> str:
    return "—" if x is None else f"{x:.{nd}g}"


def _r(x: float | None) -> str:
    """Format a ratio: three decimals below 10."""
    if x is None:
        return "—"
    return f"{x:.3f}" if x < 10 else f"{x:.1f}" if x < 100 else f"{x:.0f}"


def _speed_keys(data: dict[str, Any]) -> list[tuple[float, str]]:
    sp = sorted({c["speed"] for c in data["cells"]} | {s["speed"] for s in data["scores"]})
    return [(k, ps) for k in sp for ps in PLANT_SETS
            if any(s["speed"] == k and s["plants"] == ps for s in data["scores"])]


def _header(data: dict[str, Any]) -> list[str]:
    p = data["protocol"]
    nom = p["noise_seeds"]
    lines = []
    if p["quick"]:
        lines += ["**QUICK RUN: shortened references, fewer runs; the numbers are not "
                  "comparable with a full run.**", ""]
    if not data["complete"]:
        lines += ["**INCOMPLETE: interrupted; the cells below are those that finished.**", ""]
    lines.append(
        f"Calibration {p['calibration_id']}; references {', '.join(p['references'])} at "
        f"{', '.join(f'×{k:g}' for k in p['speeds'])}"
        + (f" (quick: time scale {p['time_scale']:g} at ×1, k times that at ×k, at most 1)"
           if p["time_scale"] != 1.0 else "")
        + f"; nominal: the nominal plant, mean over noise seed{'s' if len(nom) > 1 else ''} "
        + ", ".join(map(str, nom))
        + ("" if not p["n_test_plants"] else
           f"; test: {p['n_test_plants']} randomised test plants"
           + (f" (seeds {p['test_plant_seeds'][0]}–{p['test_plant_seeds'][-1]})"
              if p["test_plant_seeds"] else "")
           + f", noise seed {p['test_plant_noise_seed']}, mean and worst")
        + ". Ratio: true-pose RMSE over that of SMC-NDO with the paper's gains on the same "
        "run, mean over the runs (1.0 = the paper's SMC-NDO, lower is better). RMSE in µm (Z) "
        "and µrad (θx, θy). `*`: at the sensor-noise floor (noise-free true RMSE below "
        f"{p['noise_floor_ratio']:g} of the noisy one).")
    return lines


def score_table(data: dict[str, Any], plant_labels: dict[str, str] | None = None) -> str:
    """Return the scores as a Markdown table: a row per entry, a column per speed and plant set.

    Parameters
    ----------
    data : dict
        A ``scoreboard.json`` content.
    plant_labels : dict, optional
        The plant sets' names in the header (default their own, ``nominal`` and ``test``).

    Returns
    -------
    str
        The table's lines, without a final newline; ``—`` where an entry has no score.
    """
    labels = plant_labels or {}
    keys = _speed_keys(data)
    lines = ["| entry | " + " | ".join(f"×{k:g} {labels.get(ps, ps)}" for k, ps in keys)
             + " |", "|---|" + "---:|" * len(keys)]
    score = {(s["entry"], s["speed"], s["plants"]): s["score"] for s in data["scores"]}
    for nm in (e["name"] for e in data["entries"]):
        lines.append(f"| {nm} | " + " | ".join(_r(score.get((nm, k, ps))) for k, ps in keys)
                     + " |")
    return "\n".join(lines)


def summary_text(data: dict[str, Any]) -> str:
    """Return the scores and the mean-ratio matrix as Markdown (what ``ztt scoreboard`` prints).

    Rows of the matrix are reference × speed × plant set, columns the entries;
    each value is the mean over the axes of the cell's ratio.
    """
    names = [e["name"] for e in data["entries"]]
    out = ["Score (mean ratio over references and axes):", "", score_table(data), "",
           _RATIO_LEGEND, ""]
    cell = {(c["entry"], c["reference"], c["speed"], c["plants"]): c for c in data["cells"]}
    rows = list(dict.fromkeys((c["reference"], c["speed"], c["plants"]) for c in data["cells"]))
    rows.sort(key=lambda r: (data["protocol"]["references"].index(r[0])
                             if r[0] in data["protocol"]["references"] else 99, r[1],
                             PLANT_SETS.index(r[2])))
    out += ["Ratio per cell (mean over axes):", "",
            "| reference | speed | plants | " + " | ".join(names) + " |",
            "|---|---|---|" + "---:|" * len(names)]
    for r in rows:
        vals = []
        for nm in names:
            c = cell.get((nm, *r))
            if c is None:
                vals.append("")
            elif c["diverged"]:
                vals.append(f"div {c['diverged']}")
            else:
                vals.append(_r(c["ratio_mean"]) + ("*" if c["noise_floor"] else ""))
        out.append(f"| {r[0]} | ×{r[1]:g} | {r[2]} | " + " | ".join(vals) + " |")
    floor = data["protocol"]["noise_floor_ratio"]
    out += ["", _RATIO_LEGEND + f" `*`: at the sensor-noise floor (the noise-free true-pose "
            f"RMSE is below {floor:g} of the noisy one: most of the error is the sensor's). "
            "`div N`: N runs diverged."]
    return "\n".join(out) + "\n"


def _ax3(d: dict[str, float | None] | None, fmt: Callable[[float | None], str] = _f) -> str:
    return "—" if d is None else ", ".join(fmt(d[a]) for a in AXES)


def scoreboard_markdown(data: dict[str, Any]) -> str:
    """Return ``scoreboard.md``: protocol, entries, scores, the ratio matrix and every cell."""
    lines = ["# Scoreboard: the test protocol (docs/model.md §7)", "", *_header(data), "",
             "## Entries", "", "| name | kind | controller | gains | from |",
             "|---|---|---|---|---|"]
    for e in data["entries"]:
        src = e.get("agent_dir") or e.get("gains_file") or ""
        if e["kind"] == "ilc":
            src = (f"{e['trials']} trials over {e['ilc_base']}"
                   + (f" (gains {e['gains_file']})" if e.get("gains_file") else "")
                   + (f", {e['design']} design" if e.get("design") == "quick" else ""))
        lines.append(f"| {e['name']} | {e['kind']} | {e['controller']} | "
                     f"{'paper' if e['gains'] is None else 'tuned'} | {src} |")
    if data["notes"]:
        lines += ["", *(f"- note: {n}" for n in data["notes"])]
    lines += ["", "## Summary", "",
              summary_text(data), "## Cells", "",
              "Per axis (Z, θx, θy): true-pose RMSE (mean; worst of the test plants), "
              "measured-pose RMSE, the noise-free true-pose RMSE, the ratio; samples saturated "
              "and out of probe range, diverged runs.", "",
              "| entry | reference | speed | plants | true | true worst | measured | "
              "noise-free true | ratio | sat. | probe out | div. |",
              "|---|---|---|---|---|---|---|---|---|---:|---:|---:|"]
    for c in data["cells"]:
        lines.append(f"| {c['entry']} | {c['reference']} | ×{c['speed']:g} | {c['plants']} | "
                     f"{_ax3(c['rmse_true'])} | {_ax3(c['rmse_true_worst'])} | "
                     f"{_ax3(c['rmse_measured'])} | {_ax3(c['rmse_true_noise_free'])} | "
                     f"{_ax3(c['ratio'], _r)} | {c['saturated']} | {c['probe_out']} | "
                     f"{c['diverged']} |")
    ilc = [c for c in data["cells"] if c.get("ilc")]
    if ilc:
        lines += ["", "## ILC", "",
                  "Per ILC cell: its base, the true-pose RMSE ratio to the base on the same "
                  "runs (Z, θx, θy; mean), the measured-pose RMSE of the first and last trial "
                  "(µm, µrad), the worst trial-to-trial step and the runs whose plant stopped "
                  "learning at the 1.05 guard.", "",
                  "| entry | reference | speed | plants | base | ratio to base | mean | "
                  "measured, trial 0 | measured, last trial | worst step | stopped |",
                  "|---|---|---|---|---|---|---:|---|---|---:|---:|"]
        for c in ilc:
            r = c["ilc"]
            tr = r.get("trial_rmse_measured")
            first = None if tr is None else {a: tr[a][0] for a in AXES}
            last = None if tr is None else {a: tr[a][-1] for a in AXES}
            lines.append(f"| {c['entry']} | {c['reference']} | ×{c['speed']:g} | "
                         f"{c['plants']} | {r['base']} | {_ax3(r['ratio_to_base'], _r)} | "
                         f"{_r(r['ratio_to_base_mean'])} | {_ax3(first)} | {_ax3(last)} | "
                         f"{_r(r.get('worst_step'))} | {r.get('stopped', '—')} |")
    lines += ["", timing_text(data), ""]
    return "\n".join(lines)


def timing_text(data: dict[str, Any]) -> str:
    """Return the wall time of a run and its parts in one line (ILC entries per speed)."""
    t = data["timings"]
    by_speed = data.get("ilc_timings_by_speed", {})
    parts = [f"controllers {t['controllers_s']:.1f} s"]
    for k, v in t.items():
        if k in ("total_s", "estimate_s", "controllers_s"):
            continue
        name = k[:-2]
        sp = by_speed.get(name)
        parts.append(f"{name} {v:.1f} s" + (" (" + ", ".join(
            f"×{x} {y:.1f} s" for x, y in sp.items()) + ")" if sp else ""))
    return (f"Wall time {t['total_s']:.1f} s (estimated {t['estimate_s']:.0f} s): "
            + "; ".join(parts) + ".")


def write_scoreboard(data: dict[str, Any], out_dir: str | Path,
                     figure: bool = True) -> list[Path]:
    """Write ``scoreboard.json``, ``scoreboard.md`` and (``figure``) the figures.

    The figures are ``scoreboard.png`` and, for an ILC entry, one
    ``ilc_<reference>.png`` per reference (:mod:`ztt.experiments.ilc_figure`).

    Parameters
    ----------
    data : dict
        From :func:`run_scoreboard`.
    out_dir : str or Path
        Created if missing.
    figure : bool

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "scoreboard.json", json.dumps(data, indent=2, allow_nan=False)
                      + "\n")
    write_text_atomic(out / "scoreboard.md", scoreboard_markdown(data))
    files = [out / "scoreboard.json", out / "scoreboard.md"]
    if figure:
        files.append(write_figure(data, out / "scoreboard.png"))
        files += write_ilc_figures(data, out)
    return files


def run_and_report(cfg: ScoreboardConfig, out_dir: str | Path, *, figure: bool = True,
                   progress: bool = True, log: Callable[[str], None] = log_stderr) -> bool:
    """Run ``cfg``, write its files under ``out_dir`` and print the summary table.

    Parameters
    ----------
    cfg : ScoreboardConfig
    out_dir : str or Path
    figure : bool
        Also draw ``scoreboard.png``.
    progress : bool
        Show the progress bar.
    log : callable
        Receives the plan and the notes (stderr by default).

    Returns
    -------
    bool
        The run completed (False: interrupted; the finished cells are written).
    """
    data = run_scoreboard(cfg, log=log, progress=progress)
    files = write_scoreboard(data, out_dir, figure=figure)
    print(("QUICK RUN (numbers not comparable)\n\n" if cfg.quick else "")
          + ("INCOMPLETE (interrupted)\n\n" if not data["complete"] else "")
          + summary_text(data))
    print(timing_text(data))
    print(f"wrote {', '.join(p.name for p in files)} under {out_dir}/ "
          f"({data['timings']['total_s']:.1f} s)")
    return bool(data["complete"])

