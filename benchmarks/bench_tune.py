"""Throughput of the tuner: the README's tune command with and without pruning, in one run.

Prints (and writes ``--out``, default ``results/bench_tune.json``):

1. SMC-NDO objective evaluations per second on the default training set
   (``ztt tune`` defaults: 12 random curves, two per band, × 8 plants), in full
   and stage by stage (``--pruner bound``'s way, every stage run);
2. Optuna's own cost per trial (ask + tell, no simulation) per sampler
   (``--samplers``), over 200 trials in memory, and for TPE also on the
   journal file ``ztt tune`` uses;
3. the README's tune command (``ztt tune smc_ndo --eval-processes 2``: the
   default study, 1000 TPE trials, ``--pruner bound``, each batch shared over
   two processes) and the same study with ``--pruner none``, one after the
   other: trials per second of the study, the time of the choice on
   validation and of the whole command, the CPU time per trial (all
   processes; what other users of the machine do not change), the chosen
   trial and its validation score beside the shipped gains'
   (``baselines/data/smc_ndo_tuned.json``).

With one study worker (the default) the two studies are one sampler stream,
and the script also says whether they made the same trials and the same
choice (the bound pruner's claim). With ``--full-choice`` it also times
re-scoring every candidate of the pruned study in full on validation, as a
choice without early stops would.

Asserts nothing. Run: ``python benchmarks/bench_tune.py`` (about 5 minutes on
2 free cores; ``--trials`` for a shorter study). The machine may be shared,
so the two studies run back to back and their ratio is the figure to read.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import optuna  # noqa: E402
from _timing import best_of  # noqa: E402

from baselines.gains_file import gains_file_metadata  # noqa: E402
from tuning.objective import Objective  # noqa: E402
from tuning.samplers import SAMPLERS, make_sampler  # noqa: E402
from tuning.storage import open_storage  # noqa: E402
from tuning.study import TuneConfig  # noqa: E402
from ztt.cli import main as ztt_main  # noqa: E402

warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
optuna.logging.set_verbosity(optuna.logging.WARNING)

#: The shipped gains' validation score may be matched within this fraction.
WITHIN = 0.05
#: The README's command should finish within this [s] on 2 free cores.
BUDGET_S = 180.0


def evaluations(cfg: TuneConfig, batch: int = 8) -> dict[str, float]:
    """Objective evaluations per second: one call over the whole set, and stage by stage."""
    obj = Objective(cfg.space(), cfg.training_set())
    rng = np.random.default_rng(0)
    dists = cfg.space().distributions()

    def draw() -> dict[str, float]:
        return {k: float(np.exp(rng.uniform(np.log(d.low), np.log(d.high)))) if d.log
                else float(rng.uniform(d.low, d.high)) for k, d in dists.items()}

    sets = [draw() for _ in range(batch)]
    obj(sets)  # warm (compiles on a cold cache, packs the batches)
    obj.bounded(sets, None)
    t_full = best_of(lambda: obj(sets))
    t_staged = best_of(lambda: obj.bounded(sets, None))
    rs = obj.refset
    steps = len(rs.references) * len(rs.plants) * rs.references[0].n_steps
    return {"runs_per_evaluation": len(rs.references) * len(rs.plants),
            "samples_per_evaluation": steps, "stages": len(obj.stages()),
            "full_eval_per_s": batch / t_full, "staged_eval_per_s": batch / t_staged,
            "full_M_steps_per_s": batch * steps / t_full / 1e6}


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


def _cpu_s() -> float:
    """CPU time of this process and its finished children [s]."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def tune_command(argv: list[str], out: Path) -> dict[str, object]:
    """Run ``ztt tune`` with ``argv`` into ``out``; its timings and choice."""
    c0, t0 = _cpu_s(), time.perf_counter()
    code = ztt_main(["tune", *argv, "--out", str(out), "--force", "--no-progress"])
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    if code != 0:
        raise SystemExit(f"ztt tune {' '.join(argv)} exited with {code}")
    meta = json.loads((out / "gains.json").read_text())["study"]
    run, sc = meta["run"], meta["scores"]
    n = int(run["trials_this_run"])
    return {"argv": argv, "trials": n, "study_s": run["wall_s"],
            "trials_per_s": run["trials_per_s"], "choose_s": run["choose_s"],
            "study_cpu_s": run["cpu_s"], "choose_cpu_s": run["choose_cpu_s"],
            "study_cpu_ms_per_trial": 1e3 * run["cpu_s"] / max(n, 1),
            "total_s": wall, "cpu_s": cpu, "cpu_ms_per_trial": 1e3 * cpu / max(n, 1),
            "n_pruned": meta["n_pruned"], "chosen_trial": meta["chosen_trial"],
            "chosen_validation": sc["chosen_validation"]}


def full_choice_s(out: Path) -> float:
    """Time re-scoring every candidate of the study in ``out`` in full on validation [s]."""
    meta = json.loads((out / "gains.json").read_text())["study"]
    cfg = TuneConfig(n_trials=meta["n_trials_requested"])
    study = optuna.load_study(study_name=meta["study_name"],
                              storage=open_storage(None, out).storage)
    by_number = {t.number: t for t in study.get_trials(deepcopy=False)}
    params = [by_number[c["number"]].params for c in meta["candidates"]]
    t0 = time.perf_counter()
    Objective(cfg.space(), cfg.validation_set())(params)
    return time.perf_counter() - t0


def main() -> None:
    """Measure and print the tuner's throughput."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/bench_tune.json")
    ap.add_argument("--samplers", default="tpe",
                    help=f"samplers whose overhead to measure, of {', '.join(SAMPLERS)} "
                         "(gp takes minutes; none: skip)")
    ap.add_argument("--options", default="--eval-processes 2",
                    help="options of both studies after `ztt tune smc_ndo` (the README's: "
                         "--eval-processes 2)")
    ap.add_argument("--trials", type=int, default=None,
                    help="--n-trials of both studies (default: the default study's 1000)")
    ap.add_argument("--full-choice", action="store_true",
                    help="also time re-scoring every candidate in full on validation")
    args = ap.parse_args()
    cfg = TuneConfig()
    res: dict[str, object] = {"config": cfg.identity(), "batch": cfg.batch}
    print("SMC-NDO objective, default training set "
          f"({cfg.n_references} curves x {cfg.n_plants} plants)", flush=True)
    ev = evaluations(cfg, cfg.batch)
    res["evaluations"] = ev
    print(f"  one call ({cfg.batch} gain sets):  {ev['full_eval_per_s']:.1f} evaluations/s "
          f"({ev['full_M_steps_per_s']:.1f} M closed-loop steps/s)")
    print(f"  {ev['stages']} stages, none stopped: {ev['staged_eval_per_s']:.1f} evaluations/s")
    if args.samplers != "none":
        print("Optuna overhead per trial [ms] (ask + tell, 200 trials, batches of 8)",
              flush=True)
        res["optuna_overhead"] = optuna_overhead(cfg, args.samplers.split(","))
    shipped = gains_file_metadata("default")["made_by"]["scores"]["chosen_validation"]
    base = ["smc_ndo", *shlex.split(args.options)]
    if args.trials is not None:
        base += ["--n-trials", str(args.trials)]
    print(f"the README's command: ztt tune {' '.join(base)} (every other option at its "
          "default), then the same with --pruner none", flush=True)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in (("bound", []), ("none", ["--pruner", "none"])):
            runs[name] = tune_command(base + extra, Path(tmp) / name)
            r = runs[name]
            print(f"  --pruner {name:5s}: {r['trials_per_s']:5.1f} trials/s "
                  f"({r['trials']} trials in {r['study_s']:.1f} s, {r['n_pruned']} stopped "
                  f"early; CPU {r['study_cpu_ms_per_trial']:.0f} ms/trial); choice "
                  f"{r['choose_s']:.1f} s (CPU {r['choose_cpu_s']:.1f} s); whole command "
                  f"{r['total_s']:.1f} s (CPU {r['cpu_s']:.0f} s); chose "
                  f"#{r['chosen_trial']}, validation {r['chosen_validation']:.4f}", flush=True)
        if "--workers" not in base:
            studies = {}
            for name in runs:
                s = optuna.load_study(study_name="ztt-smc_ndo",
                                      storage=open_storage(None, Path(tmp) / name).storage)
                studies[name] = [t.params for t in s.get_trials(deepcopy=False)]
            same = (studies["bound"] == studies["none"]
                    and runs["bound"]["chosen_trial"] == runs["none"]["chosen_trial"])
            res["same_trials_and_choice"] = same
            print(f"  same trials and same choice: {'yes' if same else 'NO'}")
        if args.full_choice:
            res["full_choice_s"] = full_choice_s(Path(tmp) / "bound")
            print(f"  re-scoring every candidate in full: {res['full_choice_s']:.1f} s "
                  f"(the choice with early stops: {runs['bound']['choose_s']:.1f} s)")
    b, n = runs["bound"], runs["none"]
    rel = b["chosen_validation"] / shipped - 1.0
    res["runs"] = runs
    res["readme"] = {"shipped_validation": shipped, "relative_to_shipped": rel,
                     "within": rel <= WITHIN, "total_s": b["total_s"],
                     "budget_s": BUDGET_S}
    print(f"study speed with --pruner bound: {b['trials_per_s']:.1f} trials/s, "
          f"{b['trials_per_s'] / n['trials_per_s']:.2f}x the same study without pruning "
          f"({n['trials_per_s']:.1f} trials/s); CPU per trial of the study "
          f"{b['study_cpu_ms_per_trial']:.0f} ms against {n['study_cpu_ms_per_trial']:.0f} ms")
    print(f"the README's command: validation {b['chosen_validation']:.4f}, "
          f"{100 * rel:+.1f} % against the shipped gains' {shipped:.4f} "
          f"({'within' if res['readme']['within'] else 'NOT within'} {100 * WITHIN:.0f} %), "
          f"in {b['total_s']:.0f} s ({'within' if b['total_s'] <= BUDGET_S else 'over'} "
          f"{BUDGET_S:.0f} s), {b['cpu_s']:.0f} s of CPU over all its processes")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
