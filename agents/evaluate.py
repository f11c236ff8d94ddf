"""Test-set evaluation of a residual agent beside its base controller (docs/model.md §7).

On each test reference (star, logo, spiral as calibrated) at each speed (×1,
×5), the agent and its base controller alone run the same plants with the same
sensor noise: the nominal plant with noise seeds 0–4, and the 20 randomised
test plants (noise seed 0). Reported per cell: true- and measured-pose RMSE
per axis (mean over the runs), the agent/base ratio, saturation counts and
divergences; written as ``eval.json``, ``eval.md`` and error figures (PNG).
Nothing here trains or selects.

:func:`simulate_agent` and :func:`simulate_agent_batch` (from
:mod:`agents.rollout`) run an agent as :func:`baselines.simulate` and
:func:`baselines.simulate_batch` run a controller.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.rollout import agent_residuals, simulate_agent, simulate_agent_batch
from ztt_env.files import write_text_atomic
from ztt_env.paper import AXES

__all__ = ["simulate_agent", "simulate_agent_batch", "run_eval", "write_eval", "markdown"]

UNITS = ("um", "urad", "urad")
#: Sensor-noise seed of every run on a randomised test plant.
RANDOMISED_NOISE_SEED = 0


def _log_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _summary(rmse_true: np.ndarray, rmse_meas: np.ndarray, sat: np.ndarray,
             div: np.ndarray) -> dict[str, Any]:
    return {"rmse_true": (np.mean(rmse_true, axis=0) * 1e6).tolist(),
            "rmse_measured": (np.mean(rmse_meas, axis=0) * 1e6).tolist(),
            "saturation": int(np.sum(sat)), "diverged": int(np.sum(div)), "n_runs": len(div)}


def _cell(agent_s: dict[str, Any], base_s: dict[str, Any]) -> dict[str, Any]:
    ratio = (np.asarray(agent_s["rmse_true"]) / np.maximum(base_s["rmse_true"], 1e-30))
    return {"agent": agent_s, "base": base_s, "ratio_true": ratio.tolist(),
            "ratio_true_mean": float(np.mean(ratio))}


def run_eval(agent: Any, *, references: Sequence[str] | None = None,
             speeds: Sequence[float] | None = None, plant_sets: Sequence[str] = ("nominal",
                                                                                   "randomised"),
             log: Callable[[str], None] = _log_stderr) -> dict[str, Any]:
    """Evaluate ``agent`` and its base on the test references.

    Parameters
    ----------
    agent : agents.io.ResidualAgent
    references : sequence of str, optional
        Default :data:`ztt_env.protocol.TEST_REFERENCES`.
    speeds : sequence of float, optional
        Default :data:`ztt_env.protocol.TEST_SPEEDS` (1, 5).
    plant_sets : sequence of {"nominal", "randomised"}
    log : callable
        Receives one progress line per cell.

    Returns
    -------
    dict
        ``cells`` (list of per reference × speed × plant set results, RMSE in
        µm / µrad), ``score`` per speed (mean over cells of ``ratio_true_mean``),
        ``traces`` (nominal seed-0 error series for the figures; not JSON).
    """
    from baselines import simulate, simulate_batch
    from ztt_env.calibration import calibrated_reference
    from ztt_env.params import StageParams
    from ztt_env.protocol import (
        TEST_NOISE_SEEDS,
        TEST_PLANT_SEEDS,
        TEST_REFERENCES,
        TEST_SPEEDS,
        test_plants,
    )

    refs = list(TEST_REFERENCES if references is None else references)
    spd = [float(s) for s in (TEST_SPEEDS if speeds is None else speeds)]
    for s in plant_sets:
        if s not in ("nominal", "randomised"):
            raise ValueError(f"plant set {s!r}; allowed: ['nominal', 'randomised']")
    plants: list[StageParams] = []
    seeds: list[int] = []
    groups: dict[str, slice] = {}
    if "nominal" in plant_sets:
        groups["nominal"] = slice(len(plants), len(plants) + len(TEST_NOISE_SEEDS))
        plants += [StageParams()] * len(TEST_NOISE_SEEDS)
        seeds += list(TEST_NOISE_SEEDS)
    if "randomised" in plant_sets:
        groups["randomised"] = slice(len(plants), len(plants) + len(TEST_PLANT_SEEDS))
        plants += test_plants()
        seeds += [RANDOMISED_NOISE_SEED] * len(TEST_PLANT_SEEDS)
    ctrl = agent.controller()
    cells: list[dict[str, Any]] = []
    traces: dict[str, Any] = {}
    t0 = time.perf_counter()
    for name in refs:
        for k in spd:
            ref = calibrated_reference(name, speed=k)
            res = agent_residuals(agent, ref, plants, seeds)
            a_rt, a_rm, a_sat, a_div = [], [], [], []
            for i, (p, s) in enumerate(zip(plants, seeds, strict=True)):
                r = simulate(ref, ctrl, p, seed=s, residual=res[i])
                a_rt.append(r.metrics.rmse_true)
                a_rm.append(r.metrics.rmse_measured)
                a_sat.append(r.metrics.saturation_count)
                a_div.append(r.diverged)
                if i == 0:
                    b = simulate(ref, ctrl, p, seed=s)
                    step = max(1, ref.n_steps // 4000)
                    traces[f"{name}_x{k:g}"] = {
                        "t": ref.t[::step], "agent": r.error_true[::step] * 1e6,
                        "base": b.error_true[::step] * 1e6, "residual": res[i][::step]}
            base = simulate_batch(ref, ctrl, plants, seeds=np.asarray(seeds))
            for g, sl in groups.items():
                a_s = _summary(np.array(a_rt)[sl], np.array(a_rm)[sl], np.array(a_sat)[sl],
                               np.array(a_div)[sl])
                b_s = _summary(base.rmse_true[sl], base.rmse_measured[sl],
                               base.saturation_count[sl], base.diverged[sl])
                cell = {"reference": name, "speed": k, "plants": g, **_cell(a_s, b_s)}
                cells.append(cell)
                log(f"{name} x{k:g} {g:10s}: agent/base true RMSE " + ", ".join(
                    f"{ax} {x:.3f}" for ax, x in zip(AXES, cell["ratio_true"], strict=True))
                    + f"  (mean {cell['ratio_true_mean']:.3f}; {time.perf_counter() - t0:.0f} s)")
    score = {f"x{k:g}": float(np.mean([c["ratio_true_mean"] for c in cells if c["speed"] == k]))
             for k in spd}
    runs: dict[str, Any] = {}
    if "nominal" in groups:
        runs["nominal"] = {"noise_seeds": [int(s) for s in TEST_NOISE_SEEDS]}
    if "randomised" in groups:
        runs["randomised"] = {"plant_seeds": [int(s) for s in TEST_PLANT_SEEDS],
                              "noise_seeds": [RANDOMISED_NOISE_SEED]}
    return {"agent": agent.name, "config": agent.config.to_dict(), "runs": runs,
            "residual_scale": list(agent.residual_scale), "cells": cells, "score": score,
            "units": dict(zip(AXES, UNITS, strict=True)), "traces": traces}


def _seeds_text(seeds: Sequence[int]) -> str:
    """``"0–4"`` for a contiguous run of seeds, else the comma-separated list."""
    s = [int(x) for x in seeds]
    if len(s) > 2 and s == list(range(s[0], s[0] + len(s))):
        return f"{s[0]}–{s[-1]}"
    return ", ".join(str(x) for x in s)


def _runs_text(runs: dict[str, Any]) -> str:
    """Describe the runs of each plant set (``result["runs"]``) in words."""
    parts = []
    if "nominal" in runs:
        seeds = runs["nominal"]["noise_seeds"]
        parts.append(f"nominal: the nominal plant, noise seed{'s' if len(seeds) > 1 else ''} "
                     f"{_seeds_text(seeds)}")
    if "randomised" in runs:
        r = runs["randomised"]
        parts.append(f"randomised: the {len(r['plant_seeds'])} test plants (plant seeds "
                     f"{_seeds_text(r['plant_seeds'])}), noise seed "
                     f"{_seeds_text(r['noise_seeds'])}")
    return "; ".join(parts) if parts else "no runs"


def markdown(result: dict[str, Any]) -> str:
    """Return the evaluation as a Markdown table (RMSE in µm / µrad)."""
    lines = [f"# Agent `{result['agent']}` vs its base controller (test references)", "",
             "True-pose RMSE (Z µm, θx µrad, θy µrad), mean over the runs of each cell; "
             + _runs_text(result.get("runs", {})) + ".", "",
             "| reference | speed | plants | base true | agent true | agent/base | "
             "agent measured | sat. (base/agent) | diverged |",
             "|---|---|---|---|---|---|---|---|---|"]

    def f3(v: Sequence[float]) -> str:
        return ", ".join(f"{x:.4g}" for x in v)

    for c in result["cells"]:
        lines.append(f"| {c['reference']} | ×{c['speed']:g} | {c['plants']} | "
                     f"{f3(c['base']['rmse_true'])} | {f3(c['agent']['rmse_true'])} | "
                     f"{f3(c['ratio_true'])} (mean {c['ratio_true_mean']:.3f}) | "
                     f"{f3(c['agent']['rmse_measured'])} | {c['base']['saturation']}/"
                     f"{c['agent']['saturation']} | {c['agent']['diverged']} |")
    lines += ["", "Score (mean agent/base ratio over cells and axes): " + ", ".join(
        f"{k}: {v:.3f}" for k, v in result["score"].items()), ""]
    return "\n".join(lines)


def _figures(result: dict[str, Any], out: Path) -> list[Path]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    files = []
    for key, tr in result["traces"].items():
        fig, axs = plt.subplots(3, 1, figsize=(7, 5.5), sharex=True)
        for j, (ax, unit) in enumerate(zip(AXES, UNITS, strict=True)):
            axs[j].plot(tr["t"], tr["base"][:, j], lw=0.6, label="base")
            axs[j].plot(tr["t"], tr["agent"][:, j], lw=0.6, label="agent")
            axs[j].set_ylabel(f"{ax} err [{unit}]")
        axs[0].legend(fontsize=7, loc="upper right")
        axs[0].set_title(f"{key}: true-pose error, nominal plant, noise seed 0")
        axs[-1].set_xlabel("t [s]")
        fig.tight_layout()
        p = out / f"eval_error_{key}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p)
    return files


def write_eval(result: dict[str, Any], out: str | Path, figures: bool = True) -> list[Path]:
    """Write ``eval.json``, ``eval.md`` and (optionally) the error figures into ``out``."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    data = {k: v for k, v in result.items() if k != "traces"}
    write_text_atomic(d / "eval.json", json.dumps(data, indent=2) + "\n")
    write_text_atomic(d / "eval.md", markdown(result))
    files = [d / "eval.json", d / "eval.md"]
    if figures:
        files += _figures(result, d)
    return files
