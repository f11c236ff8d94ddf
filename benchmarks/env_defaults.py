"""Measure what the env's per-controller defaults are chosen from (docs/env.md).

For each base controller (none, PID, SMC, SMC-NDO with the paper's gains) and
``N`` training-split ``random`` curves of the env's default length (2 s path
proper), on the nominal plant and on randomised training plants, with zero
residual, it measures per curve and axis:

- ``max_err``: the peak true-pose error over the whole episode (lead-in and
  dwell included) [m, rad]: what the env's ``error_bound`` must clear;
- ``rmse``: the true-pose RMSE over the path proper [m, rad];
- ``corr_rms`` / ``corr_peak``: RMS and peak over the path proper of the
  effort that would cancel the base's own true error through the nominal
  model, ``m ë + c ė + k e`` [effort units]: what ``residual_scale`` must
  reach.

Then, for each base and a residual scale of 1, 0.3 and 0.1 times the
cancelling effort, 16 members of the vector env (randomised plants, the
env's other defaults) take random actions as an RL learner starts with them
(``clip(N(0, 1), -1, 1)`` per step and axis) for one episode each; it counts
the episodes that end early (``error_bound``): what
``EXPLORATION_FRACTION`` is chosen from.

Prints a table of quantiles over the curves and writes every per-curve
number to ``results/env_defaults.json``. Run:
``python benchmarks/env_defaults.py [N]`` (default 100 curves; about a minute).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from baselines import make_controller, simulate  # noqa: E402
from ztt_env.params import nominal_model  # noqa: E402
from ztt_env.protocol import random_references, reference_seeds, training_plants  # noqa: E402

OUT = Path("results") / "env_defaults.json"
BASES = ("none", "pid", "smc", "smc_ndo")
GUARD = 1e-2  # far beyond any error here: the runs are never stopped


def measure(n: int) -> dict:
    """Run every base controller on ``n`` training curves, nominal and randomised plants."""
    seeds = reference_seeds("train", n, seed=0)
    refs = random_references("train", seeds, duration=2.0)
    plants = {"nominal": [None] * n, "randomised": training_plants(n + 1, seed=0)[1:]}
    model = nominal_model()
    m, c, k = (np.asarray(x)[None, :] for x in (model.m, model.c, model.k))
    out: dict = {"n_curves": n, "reference_seeds": seeds.tolist(), "runs": {}}
    t0 = time.perf_counter()
    for base in BASES:
        ctrl = make_controller(base)
        for plant_name, plist in plants.items():
            rows = {"max_err": [], "rmse": [], "corr_rms": [], "corr_peak": [],
                    "diverged": []}
            for ref, p in zip(refs, plist, strict=True):
                res = simulate(ref, ctrl, p, seed=0, guard=GUARD)
                e = res.error_true
                ms = ref.metric_start
                dt = ref.dt
                ed = np.gradient(e, dt, axis=0)
                edd = np.gradient(ed, dt, axis=0)
                corr = (m * edd + c * ed + k * e)[ms:]
                rows["max_err"].append(np.max(np.abs(e), axis=0).tolist())
                rows["rmse"].append(np.sqrt(np.mean(e[ms:] ** 2, axis=0)).tolist())
                rows["corr_rms"].append(np.sqrt(np.mean(corr ** 2, axis=0)).tolist())
                rows["corr_peak"].append(np.max(np.abs(corr), axis=0).tolist())
                rows["diverged"].append(bool(res.diverged))
            out["runs"][f"{base}/{plant_name}"] = rows
            print(f"  {base:8s} {plant_name:10s} done ({time.perf_counter() - t0:5.1f} s)",
                  flush=True)
    return out


def table(out: dict) -> str:
    """Quantiles (50 / 95 / 100 %) per run, axis and quantity, in µm·µrad or effort units."""
    lines = ["run                 quantity   axis  p50        p95        max"]
    for key, rows in out["runs"].items():
        for q, scale in (("max_err", 1e6), ("rmse", 1e6), ("corr_rms", 1.0),
                         ("corr_peak", 1.0)):
            a = np.asarray(rows[q]) * scale
            for ax, name in enumerate(("Z", "thx", "thy")):
                p50, p95, pmax = np.percentile(a[:, ax], [50, 95, 100])
                lines.append(f"{key:19s} {q:10s} {name:4s} {p50:10.4g} {p95:10.4g} "
                             f"{pmax:10.4g}")
    return "\n".join(lines)


def _round_up(x: float, digits: int) -> float:
    """Round ``x > 0`` up to ``digits`` significant digits."""
    e = np.floor(np.log10(x)) - (digits - 1)
    return float(f"{np.ceil(x / 10**e - 1e-9) * 10**e:.{digits}g}")


def recommend(out: dict) -> dict:
    """The defaults the rules of docs/env.md give from these runs.

    ``error_bound``: twice the largest peak true error on any axis over every
    curve, nominal and randomised plants, rounded up to 1 significant digit.
    ``residual_scale``: per axis, the 95th percentile over curves of the
    per-curve peak cancelling effort (the larger of nominal and randomised),
    rounded up to 2 significant digits.
    """
    rec = {}
    for base in BASES:
        runs = [out["runs"][f"{base}/{p}"] for p in ("nominal", "randomised")]
        peak_err = max(float(np.max(r["max_err"])) for r in runs)
        p95 = np.max([np.percentile(np.asarray(r["corr_peak"]), 95, axis=0) for r in runs],
                     axis=0)
        rec[base] = {"error_bound": _round_up(2 * peak_err, 1),
                     "residual_scale": [_round_up(float(x), 2) for x in p95],
                     "peak_error": peak_err, "corr_peak_p95": p95.tolist()}
    return rec


def exploration(n_members: int = 16, fractions: tuple[float, ...] = (1.0, 0.3, 0.1),
                seed: int = 0) -> dict:
    """Count episodes ended early under random full-range actions, per base and scale.

    Returns ``{base: {fraction: n_ended_early}}`` out of ``n_members`` episodes.
    """
    from ztt_env import RandomizationSpec
    from ztt_env.envs import ZTTStageVectorEnv
    from ztt_env.envs.defaults import default_cancel_effort

    out: dict = {}
    for base in BASES:
        out[base] = {}
        for f in fractions:
            scale = tuple(f * x for x in default_cancel_effort(base))
            env = ZTTStageVectorEnv(n_members, base_controller=base, residual_scale=scale,
                                    randomize=RandomizationSpec())
            env.reset(seed=seed)
            rng = np.random.default_rng(seed)
            done = np.zeros(n_members, dtype=bool)
            early = np.zeros(n_members, dtype=bool)
            while not done.all():
                a = np.clip(rng.normal(0.0, 1.0, (n_members, 3)), -1.0, 1.0)
                _, _, term, trunc, _ = env.step(a)
                early |= term & ~done
                done |= term | trunc
            env.close()
            out[base][f] = int(early.sum())
            print(f"  exploration {base:8s} scale {f:g} x cancelling effort: "
                  f"{int(early.sum())}/{n_members} episodes ended early", flush=True)
    return out


def main() -> None:
    """Measure, print the table, write the JSON."""
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    out = measure(n)
    txt = table(out)
    print(txt)
    out["recommended"] = recommend(out)
    for base, r in out["recommended"].items():
        print(f"{base:8s} error_bound {r['error_bound']:.0e}  residual_scale "
              f"{r['residual_scale']}  (peak error {r['peak_error']:.3g}, p95 peak effort "
              f"{np.round(r['corr_peak_p95'], 3).tolist()})")
    out["exploration"] = exploration()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
