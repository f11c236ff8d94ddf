"""The benchmark's comparison with the paper: per-row summaries and the paper's claims.

Everything here is computed from the ``benchmark.json`` content that
:func:`ztt.experiments.bench.run_bench` builds (never typed): the paper's
values come from ``paper_results.json`` through that content, the spiral's
amplitudes and the shapes' proportions from
:mod:`ztt.experiments.calibrate`. Each check is one claim of the paper
(Ghafarian et al., "Experimental System Identification and Disturbance
Observer-based Control for a Monolithic Zθxθy Precision Positioning System")
or of the calibration's rules that the simulation could fail; the rest are
``info`` lines (counts, predictions beside the paper).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ztt.experiments.calibrate import PROPORTION_FACTOR, shape_proportion, spiral_amplitude
from ztt_env.metrics import DISPLAY_SCALE
from ztt_env.paper import AXES
from ztt_env.references import EVALUATION_NAMES

__all__ = ["acceptance", "row_summary", "ACCEPTANCE_TITLE", "RESIDUAL_BANDS", "CHECK_KINDS"]

#: Title of the acceptance block in the reports.
ACCEPTANCE_TITLE = "Against the paper (Ghafarian et al.)"
#: Factors of sim / paper counted by :func:`row_summary`.
RESIDUAL_BANDS = (1.25, 2.0)
#: Relative slack for a value that a clip placed exactly on a bound.
_ROUND = 1e-9


def _full_rows(data: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {r: v for r, v in data.get("tracking", {}).items() if r in EVALUATION_NAMES}


def row_summary(data: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Count, per controller row of Table 3, the cells within ×1.25 and ×2 of the paper.

    Parameters
    ----------
    data : dict
        ``benchmark.json`` content with a ``tracking`` block.

    Returns
    -------
    dict
        ``{"PID": {"cells": 9, "within_1.25x": k, "within_2x": k, "role": ...,
        "ratio_range": [lo, hi]}, ...}`` over the paper's references present.
        The PID cells are the calibration's residuals, the others predictions.
    """
    rows: dict[str, list[float]] = {}
    for per in _full_rows(data).values():
        for key, cell in per.items():
            if cell.get("ratio_to_paper"):
                rows.setdefault(key, []).extend(cell["ratio_to_paper"][ax] for ax in AXES)
    out = {}
    for key, ratios in rows.items():
        r = np.asarray(ratios)
        fold = np.maximum(r, 1.0 / r)
        out[key] = {"cells": int(r.size),
                    **{f"within_{b:g}x": int(np.sum(fold <= b)) for b in RESIDUAL_BANDS},
                    "ratio_range": [float(r.min()), float(r.max())],
                    "role": "residuals of the calibration fit" if key == "PID"
                    else "predictions"}
    return out


#: The kinds of check, in the order the reports list them.
CHECK_KINDS: dict[str, str] = {
    "claim": "the paper's claims, tested by the simulation",
    "consistency": "consistency of the setup (what model and calibration set)",
}


def _check(ok: bool, text: str, kind: str = "claim", **measured: Any) -> dict[str, Any]:
    """Return one check (``kind``: :data:`CHECK_KINDS`).

    A ``"claim"`` is one of the paper's that the simulation could fail; a
    ``"consistency"`` check tests what the code itself sets (a wrong setup fails it).
    """
    return {"pass": bool(ok), "text": text, "kind": kind, **measured}


def _sysid_checks(s: dict[str, Any]) -> dict[str, Any]:
    acc: dict[str, Any] = {}
    res_err = {ax: 100 * abs(v["sim"] / v["paper"] - 1) for ax, v in s["resonance_hz"].items()}
    worst = max(res_err.values())
    acc["resonances_within_1pct"] = _check(
        worst <= 1.0, f"resonances within 1 % of the paper's (worst {worst:.2f} %)",
        max_error_pct=worst)
    den = max(abs(v["error_pct"][k]) for v in s["tf"].values() for k in ("a1", "a0"))
    acc["tf_denominators_within_1pct"] = _check(
        den <= 1.0, f"TF denominators within 1 % of the paper's (worst {den:.2f} %)",
        max_error_pct=den)
    num = s["numerator_vs_predicted_pct"]
    worst_num = max(abs(x) for x in num.values())
    acc["tf_numerators_within_2pct_of_predicted"] = _check(
        worst_num <= 2.0, kind="consistency", text=
        f"TF numerators within 2 % of paper x (1-alpha)/rho = "  # the model's own ratio
        f"{s['expected_small_signal_gain_ratio']:.3f} (worst {worst_num:.2f} %)",
        error_pct=num)
    return acc


def _reference_checks(data: dict[str, Any]) -> dict[str, Any]:
    acc: dict[str, Any] = {}
    refs = {r: i for r, i in data.get("references", {}).items()
            if i.get("source") == "calibrated" and i.get("amplitude")}
    scale = 1.0 / float(data.get("time_scale", 1.0))
    if "spiral" in refs:
        amp = np.array([refs["spiral"]["amplitude"][ax] for ax in AXES]) * scale
        want = spiral_amplitude() * DISPLAY_SCALE
        dev = float(np.max(np.abs(amp / want - 1.0)))
        acc["spiral_amplitudes_are_the_papers"] = _check(
            dev <= 1e-6, kind="consistency", text="spiral amplitudes the paper's (" + ", ".join(
                f"{x:.4g}" for x in amp) + " um, urad)", max_rel_deviation=dev)
    shaped = [r for r in refs if shape_proportion(r) is not None]
    if shaped:
        props = {}
        for r in shaped:
            a = refs[r]["amplitude"]
            props[r] = a["theta_x"] / a["theta_y"] / shape_proportion(r)
        bad = [r for r, x in props.items()
               if not (1 / PROPORTION_FACTOR * (1 - _ROUND) <= x
                       <= PROPORTION_FACTOR * (1 + _ROUND))]
        acc["shapes_keep_their_proportion"] = _check(
            not bad, kind="consistency",
            text=f"θx:θy within x{PROPORTION_FACTOR:g} of the shape's own ("
            + ", ".join(f"{r} x{x:.2f}" for r, x in props.items()) + ")",
            ratio_to_shape=props, failing=bad)
    return acc


def _tracking_checks(data: dict[str, Any]) -> dict[str, Any]:
    acc: dict[str, Any] = {}
    keys = ("PID", "SMC", "SMC-NDO")
    full = {r: v for r, v in _full_rows(data).items() if all(k in v for k in keys)}
    if not full:
        return acc
    order = [f"{r} {ax}" for r, v in full.items() for ax in AXES
             if not (v["PID"]["rmse_measured"][ax] > v["SMC"]["rmse_measured"][ax]
                     > v["SMC-NDO"]["rmse_measured"][ax])]
    n = 3 * len(full)
    acc["ordering_pid_smc_ndo"] = _check(
        not order, f"PID > SMC > SMC-NDO (measured RMSE) on {n - len(order)}/{n} cells",
        failing=order, cells=n)
    imp = data["improvement_pct"]
    low = [f"{r} {ax}" for r in full for ax in AXES if imp[r][ax]["sim"] < 60.0]
    lo = min(imp[r][ax]["sim"] for r in full for ax in AXES)
    acc["improvement_at_least_60pct"] = _check(
        not low, f"improvement SMC-NDO vs PID >= 60 % on {n - len(low)}/{n} "
        f"(lowest {lo:.1f} %)", failing=low, lowest=lo)
    return acc


def acceptance(data: dict[str, Any]) -> dict[str, Any]:
    """Evaluate the paper's claims on a benchmark result.

    Parameters
    ----------
    data : dict
        ``benchmark.json`` content (possibly of an interrupted run: only the
        experiments present are judged).

    Returns
    -------
    dict
        ``{"title": ..., "checks": {name: {"pass", "text", ...}}, "info":
        [lines], "notes": [lines]}``.
    """
    checks: dict[str, Any] = {}
    info: list[str] = []
    notes: list[str] = []
    if data.get("sysid"):
        checks.update(_sysid_checks(data["sysid"]))
        ls = data["sysid"].get("large_signal_gain_ratio") or {}
        if ls and all(v is not None for v in ls.values()):
            info.append("large-signal gain / paper (full-range cycle): "
                        + ", ".join(f"{v:.3f}" for v in ls.values()))
    res = data.get("resolution", {}).get("SMC-NDO")
    if res:
        ratio = {ax: res[ax] / data["resolution_paper"][ax] for ax in AXES}
        worst = max(ratio.values())
        checks["resolution_within_1.5x"] = _check(
            worst <= 1.5, f"SMC-NDO resolution within x1.5 of the paper's (worst x{worst:.2f})",
            ratio=ratio)
    checks.update(_reference_checks(data))
    if float(data.get("speed", 1.0)) == 1.0:
        checks.update(_tracking_checks(data))
    elif data.get("tracking"):
        notes.append(f"speed x{data['speed']:g}: Table 3 is at x1, so its orderings and "
                     "improvements are not judged here")
    for key, row in data.get("row_summary", {}).items():
        info.append(f"{key}: {row['within_1.25x']}/{row['cells']} within x1.25, "
                    f"{row['within_2x']}/{row['cells']} within x2 of the paper "
                    f"({'residuals' if key == 'PID' else 'predictions'})")
    hy = data.get("hysteresis_pct", {})
    if all(k in hy for k in ("PID", "SMC", "SMC-NDO")):
        bad = [ax for ax in AXES if not (hy["SMC-NDO"][ax]["sim"] < hy["PID"][ax]["sim"]
                                         and hy["SMC-NDO"][ax]["sim"] < hy["SMC"][ax]["sim"])]
        checks["hysteresis_smc_ndo_lowest"] = _check(
            not bad, f"SMC-NDO hysteresis lowest on {3 - len(bad)}/3 axes", failing=bad)
    if "SMC" in hy:
        info.append("SMC hysteresis predicted / paper [%]: " + ", ".join(
            f"{hy['SMC'][ax]['sim']:.3f}/{hy['SMC'][ax]['paper']}" for ax in AXES))
    if data.get("quick"):
        notes.append("quick run: short references, not comparable with the paper")
    return {"title": ACCEPTANCE_TITLE, "checks": checks, "info": info, "notes": notes}
