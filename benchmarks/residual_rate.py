"""How often a residual must act to turn the paper's SMC-NDO into a better one (docs/agents.md).

The residual that makes SMC-NDO with the paper's gains behave exactly like
SMC-NDO with other gains (``--gains FILE``, e.g. ``ztt tune``'s) is
``u_other - u_paper``: both control laws run on the live measured pose and
velocity, both observers are fed the effort actually applied. This script
runs that residual in the loop on the validation-split band curves of
``ztt train`` (``ztt_env.protocol.SPEED_BANDS`` and ``MOVES_BAND``, 2 curves
each, on the nominal plant and 3 randomised training plants) and updates it
every ``D`` plant samples, holding it in between as an agent with
``control_decimation = D`` does, clipped to the shipped agent's bound (3x
the env's default, ``agents.env_settings.default_bound``) or not. The result is then
replayed through ``baselines.simulate`` like an agent's (docs/agents.md).

With ``D = 1`` the residual reproduces the other controller's run; the
ratios say what a residual could gain at that rate and whether the bound
allows it; with ``D > 1`` they say what holding the residual costs. Prints a
table and writes ``results/residual_rate.json``. Run:
``python benchmarks/residual_rate.py --gains results/tune/gains.json
[--decimations 1,2,10]`` (about 10 s per decimation and bound).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from agents.config import AgentConfig  # noqa: E402
from agents.curves import curve_bands  # noqa: E402
from agents.env_settings import default_bound  # noqa: E402
from agents.rollout import replay_env  # noqa: E402
from baselines import make_controller, simulate  # noqa: E402
from baselines.gains_file import read_gains_file  # noqa: E402
from ztt_env.loop import kernels as K  # noqa: E402
from ztt_env.loop.codegen import loop_module  # noqa: E402
from ztt_env.protocol import band_references, reference_seeds, training_plants  # noqa: E402

OUT = Path("results") / "residual_rate.json"
BIG = 1e4  # the env's residual scale here [effort units]: the bound is applied by the script


def _curves() -> tuple[list[Any], list[Any], list[int], list[str]]:
    cfg = AgentConfig()
    bands = curve_bands(cfg)
    if bands is None:
        raise SystemExit(f"curves={cfg.curves!r} draws no speed bands; this benchmark needs them")
    refs0 = band_references("validation", reference_seeds("validation", 2 * len(bands), seed=0),
                            duration=cfg.episode_duration, bands=bands)
    plants0 = training_plants(4, seed=777)
    refs = [r for r in refs0 for _ in plants0]
    plants = [p for _ in refs0 for p in plants0]
    seeds = [j for _ in refs0 for j in range(len(plants0))]
    names = [bands[(i // len(plants0)) % len(bands)].name for i in range(len(refs))]
    return refs, plants, seeds, names


def run(refs: list[Any], plants: list[Any], seeds: list[int], paper: Any, other: Any,
        decimation: int, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Run the oracle residual held over ``decimation`` samples; return ratios and peaks.

    Parameters
    ----------
    refs, plants, seeds : list
        Per run, the reference, the plant (``StageParams``) and the sensor-noise
        seed (``baselines.simulate(seed=...)``'s).
    paper : baselines.Controller
        SMC-NDO with the paper's gains: the env's base controller here.
    other : baselines.Controller
        The controller the residual turns it into.
    decimation : int
        Plant samples per residual update (>= 1).
    bound : numpy.ndarray, shape (3,)
        Clip of the residual per axis [effort units] (inf: none).

    Returns
    -------
    ratio : numpy.ndarray, shape (n_runs, 3)
        True-pose RMSE with the residual over the paper's alone (inf: the run
        diverged, or the env ended it early: the probe out of range).
    peak : numpy.ndarray, shape (3,)
        Largest residual applied [effort units].
    """
    if not np.array_equal(paper.pack(), make_controller("smc_ndo").pack()):
        raise ValueError("paper must be SMC-NDO with the paper's gains (the env's base here)")
    n = len(refs)
    env = replay_env(AgentConfig(control_decimation=1),
                     {"residual_scale": [BIG] * 3, "reward_weights": [1 / 3] * 3},
                     refs, plants, seeds)
    task = env.task
    st = task.batch.st
    law_p, law_o = loop_module(paper.law), loop_module(other.law)  # each law's compiled loop
    cp_p, cp_o = paper.pack()[None], other.pack()[None]
    cs_p, cs_o = (np.zeros((n, K.S_LAW + c.law_module().N_STATE)) for c in (paper, other))
    u_p, u_o = np.zeros(3), np.zeros(3)
    length = max(r.n_steps for r in refs)
    res = np.zeros((n, length, 3))
    held = np.zeros((n, 3))
    live = np.ones(n, dtype=bool)
    stopped = np.zeros(n, dtype=bool)  # ended by the env before its reference's end
    for k in range(length):
        for i in range(n):
            ref = refs[i]
            j = min(int(task.k[i]), ref.n_steps - 1)
            q, v = st.q_meas[i].copy(), st.vel[i].copy()
            law_p.py_step(cp_p, cs_p[i:i + 1], q, v, ref.pos[j], ref.vel[j], ref.acc[j], u_p)
            law_o.py_step(cp_o, cs_o[i:i + 1], q, v, ref.pos[j], ref.vel[j], ref.acc[j], u_o)
            if k % decimation == 0:
                held[i] = np.clip(u_o - u_p, -bound, bound)
            a = held[i] if live[i] else np.zeros(3)
            res[i, k] = a
            law_p.py_observe(cp_p, cs_p[i:i + 1], q, v, u_p + a)
            law_o.py_observe(cp_o, cs_o[i:i + 1], q, v, u_p + a)
        _, _, term, trunc, _ = env.step(res[:, k] / BIG)
        stopped |= live & term
        live &= ~(term | trunc)
        if not live.any():
            break
    env.close()
    ratio = np.zeros((n, 3))
    for i in range(n):
        base = simulate(refs[i], paper, plants[i], seed=seeds[i])
        x = simulate(refs[i], paper, plants[i], seed=seeds[i],
                     residual=res[i, :refs[i].n_steps])
        bad = x.diverged or stopped[i]
        ratio[i] = np.inf if bad else x.metrics.rmse_true / base.metrics.rmse_true
    return ratio, np.max(np.abs(res), axis=(0, 1))


def main() -> None:
    """Print the table and write :data:`OUT`."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", required=True, help="the other gains (ztt tune's gains.json)")
    ap.add_argument("--decimations", default="1,2,10",
                    help="comma-separated plant samples per residual update (default 1,2,10)")
    args = ap.parse_args()
    decims = [int(x) for x in args.decimations.split(",")]
    if not decims or min(decims) < 1:
        raise SystemExit(f"--decimations {args.decimations!r}: integers >= 1")
    if not Path(args.gains).is_file():
        raise SystemExit(f"--gains {args.gains!r}: no such file")
    paper = make_controller("smc_ndo")
    other = make_controller("smc_ndo", gains=read_gains_file(args.gains, "smc_ndo"))
    bound = np.asarray(default_bound(AgentConfig()), dtype=float)
    refs, plants, seeds, names = _curves()
    bands = list(dict.fromkeys(names))
    rows = []
    t0 = time.perf_counter()
    print(f"residual = u(--gains) - u(paper) on {len(refs)} validation runs; true-pose RMSE "
          "over the paper's alone, mean and worst per band, axes Z, θx, θy")
    for d in decims:
        for clip in (False, True):
            b = bound if clip else np.full(3, np.inf)
            ratio, peak = run(refs, plants, seeds, paper, other, d, b)
            row: dict[str, Any] = {"decimation": d, "bound": b.tolist() if clip else None,
                                   "peak": peak.tolist(), "bands": {}}
            label = f"D={d:<3d} {'bound ' + str(b.round(2).tolist()) if clip else 'no bound':<28}"
            print(f"{label} peak residual {np.round(peak, 3).tolist()} effort units")
            for name in bands:
                r = ratio[[i for i, x in enumerate(names) if x == name]]
                mean = np.where(np.isfinite(r).all(axis=0), r.mean(axis=0), np.inf)
                row["bands"][name] = {"mean": mean.tolist(), "worst": r.max(axis=0).tolist()}
                print(f"    {name:<10} {np.round(mean, 3).tolist()} worst "
                      f"{np.round(r.max(axis=0), 3).tolist()}", flush=True)
            rows.append(row)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"gains": args.gains, "n_runs": len(refs), "rows": rows},
                              indent=2) + "\n")
    print(f"wrote {OUT} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
