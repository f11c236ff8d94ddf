"""The cells and scores of ``scoreboard.json`` from the runs' metrics.

A cell's ratio is :func:`ztt_env.score.cell_ratio` against the paper's
SMC-NDO on the same runs; an entry's score at a speed and plant set is
:func:`ztt_env.score.score` of its cells' ratios (docs/model.md §7).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ztt.scoreboard.config import PLANT_SETS, Case
from ztt.scoreboard.entries import Entry, RunMetrics
from ztt_env.metrics import DISPLAY_SCALE
from ztt_env.paper import AXES
from ztt_env.score import cell_ratio, score

#: Noise-free over noisy true-pose RMSE (mean over axes) below which a cell is at the
#: sensor-noise floor: most of its error is the sensor's.
NOISE_FLOOR_RATIO = 0.5


def _axes(v: np.ndarray) -> dict[str, float | None]:
    return {a: _finite(float(x) * DISPLAY_SCALE) for a, x in zip(AXES, v, strict=True)}


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _finite_mean(x: np.ndarray) -> np.ndarray:
    """Mean over axis 0 of the finite entries (NaN where there is none)."""
    ok = np.isfinite(x)
    cnt = ok.sum(axis=0)
    tot = np.where(ok, x, 0.0).sum(axis=0)
    return np.divide(tot, cnt, out=np.full(tot.shape, np.nan), where=cnt > 0)


def _ilc_fields(m: RunMetrics, base: RunMetrics | None, base_name: str, noisy: slice,
                trials: int) -> dict[str, Any]:
    """Return the ``"ilc"`` record of an ILC cell: its base, the ratio to it, the trials."""
    out: dict[str, Any] = {"base": base_name, "ratio_to_base": None, "ratio_to_base_mean": None}
    if base is not None:
        r = cell_ratio(m.rmse_true[noisy], base.rmse_true[noisy])
        out["ratio_to_base"] = {a: _finite(float(x)) for a, x in zip(AXES, r, strict=True)}
        out["ratio_to_base_mean"] = _finite(float(np.mean(r)))
    if m.trial_rmse_measured is not None:
        t = m.trial_rmse_measured[noisy]
        mean = _finite_mean(t)
        out["trial_rmse_measured"] = {a: [_finite(float(v) * DISPLAY_SCALE) for v in mean[:, k]]
                                      for k, a in enumerate(AXES)}
        with np.errstate(divide="ignore", invalid="ignore"):
            steps = t[:, 1:] / t[:, :-1]
        steps = steps[np.isfinite(steps)]
        out["worst_step"] = float(steps.max()) if steps.size else None
    if m.trials_run is not None and m.kept_trial is not None:
        out["stopped"] = int(np.count_nonzero(m.trials_run[noisy] < trials))
        out["kept_trial_min"] = int(np.min(m.kept_trial[noisy]))
    return out


def cell_record(entry: Entry, case: Case, plant_set: str, runs: tuple[slice, slice],
                m: RunMetrics, denom: RunMetrics, base: RunMetrics | None = None,
                base_name: str = "") -> dict[str, Any]:
    """Return the record of one cell (entry, case, plant set) of ``scoreboard.json``."""
    noisy, nf = runs
    rt, rm = m.rmse_true[noisy], m.rmse_measured[noisy]
    d = denom.rmse_true[noisy]
    ratio = cell_ratio(rt, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        nf_mean = np.mean(m.rmse_true[nf], axis=0)
        floor = float(np.mean(nf_mean / np.mean(rt, axis=0)))
    ratio_mean = score(ratio)
    return {
        "entry": entry.name, "reference": case.label, "speed": case.speed,
        "plants": plant_set, "n_runs": int(rt.shape[0]),
        "duration_s": float(case.reference.duration),
        "rmse_true": _axes(np.mean(rt, axis=0)),
        "rmse_true_worst": _axes(np.max(rt, axis=0)) if plant_set == "test" else None,
        "rmse_measured": _axes(np.mean(rm, axis=0)),
        "rmse_true_noise_free": _axes(nf_mean),
        "ratio": {a: _finite(float(x)) for a, x in zip(AXES, ratio, strict=True)},
        "ratio_mean": _finite(ratio_mean),
        "noise_floor": bool(math.isfinite(floor) and floor < NOISE_FLOOR_RATIO),
        "saturated": int(m.saturation_count[noisy].sum()),
        "probe_out": int(m.probe_out_count[noisy].sum()),
        "diverged": int(np.count_nonzero(m.diverged[noisy])),
        "diverged_noise_free": int(np.count_nonzero(m.diverged[nf])),
    } | ({"ilc": _ilc_fields(m, base, base_name, noisy, int(entry.trials or 0))}
         if entry.kind == "ilc" else {})


def score_records(cells: list[dict[str, Any]], entries: Sequence[Entry],
                  speeds: list[float]) -> list[dict[str, Any]]:
    """Return the ``scores`` records: per entry, speed and plant set, :func:`score` of its cells."""
    out = []
    for e in entries:
        for k in speeds:
            for ps in PLANT_SETS:
                cs = [c for c in cells if c["entry"] == e.name and c["speed"] == k
                      and c["plants"] == ps]
                if not cs:
                    continue
                vals = [c["ratio"][a] for c in cs for a in AXES]
                value = None if any(v is None for v in vals) else score(vals)
                out.append({"entry": e.name, "speed": k, "plants": ps, "score": value,
                            "references": [c["reference"] for c in cs]})
    return out

