"""The ``ztt tune`` subcommand.

``ztt tune CONTROLLER`` runs (or resumes) an Optuna study of the controller's
gains on the docs/model.md §7 training set, chooses the best trial on the
validation set and writes ``gains.json`` (the ``ztt bench --gains`` format),
``study.md``, ``trials.csv`` and figures. The tuned gains are judged on the
test set by ``ztt scoreboard --gains FILE`` (or its alias ``ztt compare``);
``ztt tune --heldout`` runs that at the end.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import multiprocessing as mp
import resource
import shlex
import signal
import sys
import time
from pathlib import Path
from typing import Any

from tuning.choice import choose, feasible_complete
from tuning.report import write_study_outputs
from tuning.samplers import PRUNERS
from tuning.space import CONTROLLER_NAMES, default_space, parse_bounds, tunable_names
from tuning.storage import open_storage
from tuning.study import (
    MULTI_OBJECTIVES,
    TuneConfig,
    counted_trials,
    create_or_load,
    run_worker,
)
from ztt.args import UsageError, choice_arg, float_arg, in_flag, in_flags, int_arg
from ztt.scoreboard import ScoreboardConfig, run_and_report, tuned_comparison
from ztt_env import StageParams
from ztt_env._version import __version__
from ztt_env.console import Progress, log_stderr
from ztt_env.loop.registry import normalise_name
from ztt_env.protocol import MAX_SEED

__all__ = ["add_parsers", "FLAGS"]

#: ``TuneConfig`` field -> the flag of ``ztt tune`` that sets it (the words of its errors).
FLAGS: dict[str, str] = {
    "controller": "CONTROLLER", "n_trials": "--n-trials", "sampler": "--sampler",
    "multi_objective": "--multi-objective", "shared": "--shared", "n_plants": "--plants",
    "n_references": "--references", "n_validation": "--validation",
    "n_validation_plants": "--validation-plants", "top_k": "--top-k",
    "band_limit": "--band-limit", "seed": "--seed", "batch": "--batch", "pruner": "--pruner",
    "cvar_alpha": "--cvar", "bounds": "--bounds", "timeout": "--timeout",
    "eval_processes": "--eval-processes", "plant": "--plant",
}
#: The words of a config's ``"unknown <what> 'x'; allowed: ..."`` -> the flag.
_WHAT = {"single-objective sampler": "--sampler", "multi-objective sampler": "--sampler",
         "multi-objective": "--multi-objective", "pruner": "--pruner",
         "controller": "CONTROLLER"}


def add_parsers(sub: Any) -> None:
    """Add the ``tune`` subcommand to ``ztt``'s subparsers."""
    # the one place of the defaults, read without building a TuneConfig (whose checks import
    # optuna: `ztt bench` on the core install must not need the tune extra)
    d = argparse.Namespace(**{f.name: f.default for f in dataclasses.fields(TuneConfig)
                              if f.default is not dataclasses.MISSING})
    p = sub.add_parser("tune", help="tune a controller's gains with Optuna (train on random "
                       "curves, choose on validation curves)")
    p.add_argument("controller", type=choice_arg(tunable_names(), normalise_name),
                   metavar="CONTROLLER", help=f"one of {', '.join(CONTROLLER_NAMES)} (or a "
                   "registered controller whose gains declare ranges)")
    p.add_argument("--n-trials", type=int_arg(lo=1), default=d.n_trials,
                   help=f"total trials of the study, over all workers and reruns ({d.n_trials})")
    p.add_argument("--timeout", type=float_arg(0.0, lo_open=True, unit="[s]"), default=d.timeout,
                   help="stop asking after this [s]")
    p.add_argument("--sampler", default=d.sampler,
                   help=f"tpe, gp, cmaes, random; multi-objective: nsga2, gp, tpe, random "
                        f"({d.sampler})")
    p.add_argument("--multi-objective", choices=MULTI_OBJECTIVES, default=d.multi_objective,
                   help="second objective: RMS effort or chattering (relative to the paper)")
    p.add_argument("--shared", action="store_true", help="one gain set for all three axes")
    p.add_argument("--plants", type=int_arg(lo=1), default=d.n_plants,
                   help=f"training plants K (nominal + K-1 randomised; {d.n_plants})")
    p.add_argument("--references", type=int_arg(lo=1), default=d.n_references,
                   help=f"training curves, in the speed bands in turn ({d.n_references}: "
                        "two per band)")
    p.add_argument("--validation", type=int_arg(lo=1), default=d.n_validation,
                   help=f"validation curves, in the bands in turn ({d.n_validation}: three "
                        "per band)")
    p.add_argument("--validation-plants", type=int_arg(lo=1), default=d.n_validation_plants,
                   help="validation plants (nominal + randomised ones training never saw; "
                        f"{d.n_validation_plants})")
    p.add_argument("--top-k", type=int_arg(lo=1), default=d.top_k,
                   help=f"best training trials re-scored on validation ({d.top_k})")
    p.add_argument("--band-limit", type=float_arg(0.0, lo_open=True, none=True),
                   default=d.band_limit, metavar="RATIO",
                   help="choose only a trial whose mean true-pose RMSE over the paper's is at "
                        "most RATIO on every band and axis of the validation set "
                        f"({d.band_limit:g}: nowhere worse than the paper's; none: no limit)")
    p.add_argument("--batch", type=int_arg(lo=1), default=d.batch,
                   help=f"trials per compiled call ({d.batch})")
    p.add_argument("--pruner", choices=PRUNERS, default=d.pruner,
                   help="bound: stop a trial as soon as its score provably cannot reach the "
                        "study's best (the same trials and choice as none, fewer runs; the "
                        "default with tpe and random); none (the default with gp and cmaes); "
                        "wilcoxon or median: Optuna's pruners over plants")
    p.add_argument("--cvar", type=float_arg(0.0, 1.0, lo_open=True, none=True),
                   default=d.cvar_alpha, metavar="ALPHA",
                   help="aggregate plants by the mean of the worst ALPHA fraction (CVaR), "
                        "ALPHA in (0, 1]; default the mean")
    p.add_argument("--bounds", default=None, metavar="NAME=LOW:HIGH,...",
                   help="override gain ranges, e.g. l=10:1e4")
    p.add_argument("--storage", default=None,
                   help="Optuna storage: a journal file (default DIR/study.journal), "
                        "sqlite:///FILE or postgresql://USER@HOST/DB")
    p.add_argument("--study-name", default=None, help="default ztt-CONTROLLER")
    p.add_argument("--workers", type=int_arg(lo=1), default=1,
                   help="worker processes on this machine (each joins the study as its next "
                        "worker and samples its own stream)")
    p.add_argument("--eval-processes", type=int_arg(lo=1), default=d.eval_processes,
                   help="processes that evaluate each batch of a worker (and the choice), "
                        "each on a share of the plants: the same trials and numbers as one "
                        f"process, on more cores ({d.eval_processes})")
    p.add_argument("--seed", type=int_arg(0, MAX_SEED), default=d.seed,
                   help="seed of the curves, plants and samplers, in [0, 2**32 - 1]; the "
                        "same on every worker of a study, whose samplers each draw a stream "
                        f"of their own from it ({d.seed})")
    p.add_argument("--plant", default=None, metavar="PLANT.json",
                   help="the nominal plant (a --plant file, e.g. a `ztt identify` twin): the "
                        "training and validation plants are it and plants drawn around it "
                        "(default the paper's stage)")
    p.add_argument("--out", default="results/tune", help="output directory (results/tune)")
    p.add_argument("--force", action="store_true",
                   help="start over: delete the study of that name and DIR's outputs")
    p.add_argument("--heldout", action="store_true",
                   help="at the end, also run `ztt compare` on the chosen gains (report only)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_tune)


def _config(args: argparse.Namespace) -> TuneConfig:
    """Build the study's config; a bad option is one line naming its flag (:data:`FLAGS`)."""
    with in_flag("--bounds"):
        bounds = parse_bounds(args.bounds)
    if bounds:
        with in_flag("--bounds", keep_what=True):
            default_space(normalise_name(args.controller), args.shared, bounds)
    plant = None
    if args.plant is not None:
        with in_flag("--plant"):
            plant = StageParams.from_file(args.plant).to_dict()
    with in_flags(FLAGS, _WHAT):
        return TuneConfig(
            controller=normalise_name(args.controller), n_trials=args.n_trials,
            sampler=args.sampler, multi_objective=args.multi_objective, shared=args.shared,
            n_plants=args.plants, n_references=args.references, n_validation=args.validation,
            n_validation_plants=args.validation_plants,
            top_k=args.top_k, band_limit=args.band_limit, seed=args.seed, batch=args.batch,
            pruner=args.pruner, cvar_alpha=args.cvar, bounds=bounds, timeout=args.timeout,
            eval_processes=args.eval_processes, plant=plant)


def _cpu_s() -> float:
    """CPU time of this process and of its children that have ended [s].

    The study's worker and evaluation processes have ended when it is read
    after the study (and after the choice), so it counts all of their work.
    """
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _best(study: Any) -> float | None:
    vals = [t.values[0] for t in feasible_complete(study)]
    return min(vals) if vals else None


def _show(bar: Progress, study: Any) -> None:
    """Show the study's counted trials and its best feasible score on ``bar``."""
    best = _best(study)
    bar.update(counted_trials(study), f"best {best:.4f}" if best is not None else "")


def _run_one_worker(cfg: Any, storage: str | None, out: str, study_name: str,
                    index: int) -> None:
    """Run the ``index``-th process of a ``--workers`` run (in its own process).

    ``index`` only names the process in messages: the worker takes its number in
    the study, which seeds its sampler, from the storage when it joins.
    """
    import optuna  # the tune extra: `ztt --help` and `ztt bench` run without it

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    run_worker(cfg, open_storage(storage, out), study_name)


def _worker_entry(body: Any, index: int, *args: Any) -> None:
    """Body of a ``--workers`` child process: ``body(*args, index)``, one line on failure.

    A Ctrl-C ends the child quietly (exit code 0: the parent reports the
    interruption); any exception prints one line naming the worker and exits
    with code 1, which the parent turns into a ``ztt: error`` (exit 2).
    """
    try:
        body(*args, index)
    except KeyboardInterrupt:
        pass
    except Exception as exc:  # noqa: BLE001 - reported in one line, the parent fails the run
        log_stderr(f"ztt tune: worker {index}: {type(exc).__name__}: {exc}")
        sys.exit(1)


def _failed_workers(exit_codes: list[int | None], interrupted: bool) -> str | None:
    """Describe the workers that failed (``None`` if none did).

    A worker fails if its exit code is non-zero, except a Ctrl-C of the whole
    run (``-SIGINT``) when the parent was interrupted too.
    """
    bad = [(i, c) for i, c in enumerate(exit_codes)
           if c != 0 and not (interrupted and c == -signal.SIGINT)]
    if not bad:
        return None
    return ", ".join(f"worker {i} exited with code {c}" for i, c in bad)


def _force(handle: Any, study_name: str, out: Path, default_storage: bool) -> None:
    import optuna  # the tune extra: `ztt --help` and `ztt bench` run without it

    with contextlib.suppress(KeyError):
        optuna.delete_study(study_name=study_name, storage=handle.storage)
    for name in ("gains.json", "study.md", "trials.csv", "pareto.json", "history.png",
                 "importances.png", "pareto_front.png", "scoreboard.json",
                 "scoreboard.md", "scoreboard.png"):
        (out / name).unlink(missing_ok=True)
    if default_storage:
        for p in (out / "study.journal", out / "study.journal.ztt-lock"):
            p.unlink(missing_ok=True)


def _metadata(cfg: Any, study: Any, handle: Any, choice: Any, train_paper: float,
              stats: dict[str, Any]) -> dict[str, Any]:
    from optuna.trial import TrialState  # the tune extra, as in _force

    trials = study.get_trials(deepcopy=False)
    space = cfg.space()
    feas = [c for c in choice.candidates if not c["paper"]]
    best_train = min(choice.candidates, key=lambda c: c["train_score"])
    tr, va = cfg.training_set(), cfg.validation_set()
    return {
        "controller": cfg.controller, "study_name": study.study_name,
        "storage": handle.url, "sampler": cfg.sampler, "seed": cfg.seed,
        "multi_objective": cfg.multi_objective, "shared": cfg.shared, "pruner": cfg.pruning,
        "cvar_alpha": cfg.cvar_alpha, "band_limit": cfg.band_limit, "space": space.to_dict(),
        "n_trials_requested": cfg.n_trials, "n_trials_counted": counted_trials(study),
        "n_complete": sum(t.state == TrialState.COMPLETE for t in trials),
        "n_pruned": sum(t.state == TrialState.PRUNED for t in trials),
        "n_infeasible": sum(bool((t.user_attrs.get("reason") or {}).get("infeasible"))
                            for t in trials),
        "training": {**tr.info, "n_references": len(tr.references)},
        "validation": {**va.info, "n_references": len(va.references)},
        "paper_gains": space.paper_gains().to_dict(), "gains": choice.gains,
        "chosen_trial": choice.trial_number, "chosen_params": choice.params,
        "scores": {"paper_train": train_paper, "paper_validation": choice.paper_validation_score,
                   "best_train": best_train["train_score"],
                   "best_train_trial": best_train["number"],
                   "best_train_validation": best_train["validation_score"],
                   "chosen_train": choice.train_score,
                   "chosen_validation": choice.validation_score},
        "candidates": choice.candidates, "pareto": choice.pareto,
        "n_tuned_candidates": len(feas), "run": stats,
    }


def _cmd_tune(args: argparse.Namespace) -> int:
    import optuna  # the tune extra: `ztt --help` and `ztt bench` run without it

    cfg = _config(args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {args.out!r} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study_name = args.study_name or f"ztt-{cfg.controller}"
    with in_flag("--storage"):
        handle = open_storage(args.storage, out)
    if args.force:
        _force(handle, study_name, out, args.storage is None)
        handle = open_storage(args.storage, out)
    t0, c0 = time.perf_counter(), _cpu_s()
    study = create_or_load(cfg, handle, study_name)
    start = counted_trials(study)
    log_stderr(f"study {study_name!r} in {handle.url}: {start}/{cfg.n_trials} trials so far; "
         f"{cfg.n_references} training curves x {cfg.n_plants} plants, batch {cfg.batch}, "
         f"sampler {cfg.sampler}, pruner {cfg.pruning}, {args.workers} worker(s) x "
         f"{cfg.eval_processes} evaluation process(es)")
    bar = Progress(cfg.n_trials, start, unit="trial", enabled=not args.no_progress)
    interrupted = False
    if args.workers == 1:
        try:
            st = run_worker(cfg, handle, study_name, on_batch=lambda s, _st: _show(bar, s))
            interrupted = st.interrupted
            stats = {"workers": 1, "worker": st.worker, "sampler_seed": st.sampler_seed,
                     "eval_s": st.eval_s, "batches": st.batches}
        except KeyboardInterrupt:  # before the first batch (building the training set)
            interrupted = True
            stats = {"workers": 1}
    else:
        ctx = mp.get_context("spawn")
        procs = [ctx.Process(target=_worker_entry,
                             args=(_run_one_worker, i, cfg, args.storage, str(out),
                                   study_name))
                 for i in range(args.workers)]
        for p in procs:
            p.start()
        try:
            while any(p.is_alive() for p in procs):
                time.sleep(1.0)
                _show(bar, study)
        except KeyboardInterrupt:
            interrupted = True
        for p in procs:
            p.join()
        codes = [p.exitcode for p in procs]
        failed = _failed_workers(codes, interrupted)
        if failed is not None:
            bar.close()
            raise ValueError(f"{failed} (reason above); the study is not chosen; its finished "
                             f"trials are kept in {handle.url}: fix the cause and rerun to "
                             "resume")
        stats = {"workers": args.workers, "exit_codes": codes}
    _show(bar, study)
    bar.close()
    wall = time.perf_counter() - t0
    done = counted_trials(study) - start
    rate = done / wall if wall > 0 else None
    stats.update({"wall_s": wall, "trials_this_run": done, "trials_per_s": rate,
                  "cpu_s": _cpu_s() - c0})
    from optuna.trial import TrialState

    n_pruned = len(study.get_trials(deepcopy=False, states=(TrialState.PRUNED,)))
    log_stderr(f"{done} trials in {wall:.1f} s "
               f"({'-' if rate is None else f'{rate:.1f}'} trials/s"
               + (f"; {n_pruned} stopped early by --pruner {cfg.pruning}" if n_pruned else "")
               + ")"
               + (" (interrupted: finished trials are kept; rerun to resume)" if interrupted
                  else ""))
    log_stderr(f"choosing: the best {cfg.top_k} trials re-scored on {cfg.n_validation} "
               f"validation curves x {cfg.n_validation_plants} plants")
    tc, cc = time.perf_counter(), _cpu_s()
    choice = choose(cfg, study, progress=log_stderr)
    stats["choose_s"], stats["choose_cpu_s"] = time.perf_counter() - tc, _cpu_s() - cc
    log_stderr(f"chose trial #{choice.trial_number} (validation {choice.validation_score:.4f}) "
               f"in {stats['choose_s']:.1f} s")
    if any(c["paper"] and c["number"] == choice.trial_number for c in choice.candidates):
        log_stderr(f"the chosen trial #{choice.trial_number} is the paper's own gains: no tuned "
                   "candidate was feasible on every validation run and within --band-limit "
                   f"{cfg.band_limit if cfg.band_limit is not None else 'none'} (more "
                   "--n-trials, or a larger --top-k, gives the choice more candidates)")
    paper_train = next((c["train_score"] for c in choice.candidates if c["paper"]), 1.0)
    meta = _metadata(cfg, study, handle, choice, paper_train, stats)
    meta["argv"] = ["ztt", *getattr(args, "argv", [])]
    meta["command"] = shlex.join(meta["argv"])
    meta["ztt_version"] = __version__
    files = write_study_outputs(out, study, meta, figures=not args.no_figures)
    print((out / "study.md").read_text())  # includes the Pareto front in that mode
    print(f"wrote {', '.join(p.name for p in files)} under {out}/")
    if args.heldout and not interrupted:
        _heldout(cfg.controller, out / "gains.json", out, not args.no_figures)
    return 130 if interrupted else 0


def _heldout(controller: str, gains_path: Path, out: Path, figures: bool) -> None:
    """Run the scoreboard of the paper's and the tuned gains of ``controller`` into ``out``."""
    cfg = ScoreboardConfig(entries=tuned_comparison(controller, [str(gains_path)]))
    run_and_report(cfg, out, figure=figures, log=log_stderr)
