"""Throughput of the tuner: objective evaluations/s and Optuna's overhead per trial.

Prints (and writes ``--out``, default ``results/bench_tune.json``):

1. SMC-NDO objective evaluations per second on the default training set
   (``ztt tune`` defaults: 12 random curves, two per band, × 8 plants), batched (8 gain sets
   in one compiled call) and one by one;
2. Optuna's own cost per trial (ask + tell, no simulation) per sampler, over
   200 trials in memory, and for TPE also on the journal file ``ztt tune``
   uses (the storage's cost does not depend on the sampler);
3. end to end: a 200-trial TPE study on the default objective (journal
   storage, batch 8), trials per second.

Asserts nothing. Run: ``python benchmarks/bench_tune.py`` (a few minutes: GP dominates).
The machine is shared, so each timing is the best of a few repeats.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import optuna  # noqa: E402
from _timing import best_of  # noqa: E402

from tuning.objective import Objective  # noqa: E402
from tuning.samplers import SAMPLERS, make_sampler  # noqa: E402
from tuning.storage import open_storage  # noqa: E402
from tuning.study import TuneConfig, run_worker  # noqa: E402

warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
optuna.logging.set_verbosity(optuna.logging.WARNING)


def evaluations(cfg: TuneConfig, batch: int = 8) -> dict[str, float]:
    """Objective evaluations per second, batched and one by one."""
    obj = Objective(cfg.space(), cfg.training_set())
    rng = np.random.default_rng(0)
    dists = cfg.space().distributions()

    def draw() -> dict[str, float]:
        return {k: float(np.exp(rng.uniform(np.log(d.low), np.log(d.high)))) if d.log
                else float(rng.uniform(d.low, d.high)) for k, d in dists.items()}

    sets = [draw() for _ in range(batch)]
    obj(sets)  # warm (compiles on a cold cache)
    obj(sets[:1])
    t_batch = best_of(lambda: obj(sets))
    t_one = best_of(lambda: [obj([p]) for p in sets])
    rs = obj.refset
    steps = len(rs.references) * len(rs.plants) * rs.references[0].n_steps
    return {"runs_per_evaluation": len(rs.references) * len(rs.plants),
            "samples_per_evaluation": steps,
            "batched_eval_per_s": batch / t_batch, "one_by_one_eval_per_s": batch / t_one,
            "batched_M_steps_per_s": batch * steps / t_batch / 1e6}


def optuna_overhead(cfg: TuneConfig, samplers: list[str],
                    n_trials: int = 200) -> dict[str, dict[str, float]]:
    """Seconds per trial of ask + tell (a cheap synthetic value), per sampler and storage."""
    space = cfg.space()
    dists = space.distributions()
    x0 = space.params_from_gains(space.paper_gains())
    out: dict[str, dict[str, float]] = {}
    for name in samplers:
        row = {}
        # the sampler's cost is the same on any storage; the journal's own cost once (TPE)
        for kind in ("memory", "journal") if name == "tpe" else ("memory",):
            with tempfile.TemporaryDirectory() as tmp:
                storage = (None if kind == "memory"
                           else open_storage(str(Path(tmp) / "b.journal"), tmp).storage)
                study = optuna.create_study(storage=storage,
                                            sampler=make_sampler(name, 0, x0=x0, popsize=8))
                t0 = time.perf_counter()
                for _ in range(n_trials // 8):
                    ts = [study.ask(dists) for _ in range(8)]
                    for t in ts:
                        v = sum(np.log(p) ** 2 for p in t.params.values())
                        t.set_constraint("violations", 0.0)
                        t.set_user_attr("eval", {"per_plant": [v] * 8})
                        study.tell(t, v)
                row[f"{kind}_ms_per_trial"] = 1e3 * (time.perf_counter() - t0) / n_trials
        out[name] = row
        print(f"  {name:7s} " + "  ".join(f"{k} {v:7.2f}" for k, v in row.items()), flush=True)
    return out


def end_to_end(cfg: TuneConfig) -> dict[str, float]:
    """A whole TPE study on the default objective (journal storage), trials/s."""
    with tempfile.TemporaryDirectory() as tmp:
        h = open_storage(None, tmp)
        t0 = time.perf_counter()
        st = run_worker(cfg, h, "bench")
        wall = time.perf_counter() - t0
    return {"trials": cfg.n_trials, "wall_s": wall, "trials_per_s": cfg.n_trials / wall,
            "evaluation_share": st.eval_s / wall}


def main() -> None:
    """Measure and print the tuner's throughput."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/bench_tune.json")
    ap.add_argument("--samplers", default=",".join(SAMPLERS),
                    help="samplers whose overhead to measure (gp takes minutes)")
    args = ap.parse_args()
    cfg = TuneConfig()
    res: dict[str, object] = {"config": cfg.identity(), "batch": cfg.batch}
    print("SMC-NDO objective, default training set "
          f"({cfg.n_references} curves x {cfg.n_plants} plants)", flush=True)
    ev = evaluations(cfg, cfg.batch)
    res["evaluations"] = ev
    print(f"  batched ({cfg.batch} per call): {ev['batched_eval_per_s']:.1f} evaluations/s "
          f"({ev['batched_M_steps_per_s']:.1f} M closed-loop steps/s)")
    print(f"  one by one:              {ev['one_by_one_eval_per_s']:.1f} evaluations/s")
    print("Optuna overhead per trial [ms] (ask + tell, 200 trials, batches of 8)", flush=True)
    res["optuna_overhead"] = optuna_overhead(cfg, args.samplers.split(","))
    e2e = end_to_end(dataclasses.replace(cfg, n_trials=200))
    res["end_to_end_tpe"] = e2e
    print(f"end to end, TPE, {e2e['trials']} trials: {e2e['trials_per_s']:.1f} trials/s "
          f"({e2e['wall_s']:.1f} s, {100 * e2e['evaluation_share']:.0f} % in evaluation)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
