"""Tune the loop for a plan (:mod:`tuning.plan_loop`) and write its gains file.

1. Three TPE studies, one per axis (journal file ``OUT/study.log``), over that axis's
   SMC-NDO gains around the shipped tuned ones (:func:`tuning.plan_loop.plan_space`),
   the tuned gains enqueued first. Each round draws one trial per axis; an axis whose
   gains fault on a training curve (with the tuned gains on the others) is told so and
   keeps its tuned gains for the round; the three then run together with a plan in
   place on the training curves (:class:`tuning.plan_loop.PlanObjective`), and each
   study is told its axis's ratio.
2. Candidates: the best trial of every axis combined, the second best of every axis
   combined, the best round, and the tuned gains; each judged on validation curves of
   other plants with a plan in place. The one with the lowest validation score whose
   every band and axis is at most the tuned base alone (or the tuned gains with their
   plan), within ``SLACK``, is chosen (the tuned gains if
   none beats them).
3. ``OUT/gains.json`` (a gains file: ``ztt plan --gains OUT/gains.json``),
   ``OUT/plan_loop.json`` (every round, every candidate's validation),
   ``OUT/plan_loop.png`` and the page ``docs/reports/plan-loop.md``.

An interrupted run keeps its rounds (the journal) and resumes. Nothing here runs a test
trajectory. usage:
``python benchmarks/ship_plan_gains.py [--rounds 60] [--out DIR] [--report-only]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import optuna  # noqa: E402

from baselines import make_controller  # noqa: E402
from baselines.gains_file import read_gains_file  # noqa: E402
from tuning.plan_loop import (  # noqa: E402
    PER_AXIS,
    PlanObjective,
    axis_params,
    controller_of,
    plan_space,
)
from tuning.storage import open_storage  # noqa: E402
from ztt_env.paper import AXES  # noqa: E402

_ROOT = Path(__file__).resolve().parent.parent
REPORT = _ROOT / "docs" / "reports" / "plan-loop.md"
#: Slack of the choice's band limit: a band's mean ratio on two runs moves by a few
#: percent from one noise seed to another.
SLACK = 1.05
#: What a study is told for an axis of an infeasible round (above any feasible ratio).
INFEASIBLE = 10.0


def _studies(out: Path, tuned_params: dict, space: dict, seed: int) -> list:
    handle = open_storage(str(out / "study.log"), out)
    studies = []
    for k, ax in enumerate(AXES):
        st = optuna.create_study(study_name=f"plan_loop_{ax}", storage=handle.storage,
                                 sampler=optuna.samplers.TPESampler(seed=seed + k,
                                                                    multivariate=True),
                                 load_if_exists=True)
        if not st.trials:
            st.enqueue_trial(axis_params(tuned_params, ax))
        studies.append(st)
    return studies


def _complete(st: optuna.Study) -> list:
    return [t for t in st.trials if t.state == optuna.trial.TrialState.COMPLETE]


def _search(studies: list, space: dict, tuned: dict, obj: PlanObjective, rounds: int,
            t0: float) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    while min(len(_complete(s)) for s in studies) < rounds:
        trials = [st.ask({k: d for k, d in space.items() if k.endswith(f"_{ax}")})
                  for st, ax in zip(studies, AXES, strict=True)]
        # an axis whose gains fault (with the tuned gains on the other axes) is told so and
        # runs the round with its tuned gains: one axis's bad draw spoils no other's
        alone = [controller_of({**tuned, **t.params}) for t in trials]
        ev = obj.faults(alone)
        bad = [ev.infeasible_reason(k) for k in range(len(AXES))]
        params = {**tuned, **{k: v for t, b in zip(trials, bad, strict=True) if b is None
                              for k, v in t.params.items()}}
        sc = obj(controller_of(params)) if any(b is None for b in bad) else None
        n_round = max(len(_complete(s)) for s in studies)
        for k, (st, t) in enumerate(zip(studies, trials, strict=True)):
            reason = bad[k] or (sc.reason if sc is not None else None)
            t.set_user_attr("round", n_round)  # pairs the axes' trials of a round
            t.set_user_attr("round_score", sc.score if sc is not None else float("inf"))
            t.set_user_attr("reason", reason)
            st.tell(t, INFEASIBLE if reason else float(sc.per_axis[k]))
        best = [min(t.value for t in _complete(s)) for s in studies]
        n = len(_complete(studies[0]))
        what = ("every axis faults" if sc is None else sc.reason
                or f"{sc.score:.3f}, per axis {np.array2string(sc.per_axis, precision=3)}")
        print(f"  round {n}/{rounds}: {what}; faulting axes {sum(b is not None for b in bad)}; "
              f"best per axis {np.round(best, 3)} ({time.perf_counter() - t0:.0f} s)",
              flush=True)


def _candidates(studies: list, tuned_params: dict) -> dict[str, dict]:
    ranked = [sorted(_complete(s), key=lambda t: t.value) for s in studies]
    by_round: dict[int, list] = {}
    for s in studies:  # a round's trials carry its number (a trial's own, before it was)
        for t in _complete(s):
            by_round.setdefault(t.user_attrs.get("round", t.number), []).append(t)
    rounds = {n: (ts[0].user_attrs.get("round_score", np.inf),
                  {k: v for t in ts for k, v in t.params.items()})
              for n, ts in by_round.items() if len(ts) == len(studies)}
    best_round = min(rounds.values(), key=lambda r: r[0])[1]
    out = {"tuned": tuned_params, "best of each axis": {
        k: v for r in ranked for k, v in r[0].params.items()}, "best round": best_round}
    if all(len(r) > 1 for r in ranked):
        out["second best of each axis"] = {k: v for r in ranked for k, v in r[1].params.items()}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/plan_loop")
    ap.add_argument("--report", default=str(REPORT), help="the Markdown page written")
    ap.add_argument("--report-only", action="store_true",
                    help="write the page from OUT/plan_loop.json and stop")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.report_only:
        _report(json.loads((out / "plan_loop.json").read_text()), Path(a.report))
        return 0
    name, tuned_gains = read_gains_file("default")
    base = make_controller(name, gains=tuned_gains)
    space, tuned_params = plan_space(tuned_gains), PER_AXIS.params_from_gains(tuned_gains)
    print(f"plan loop: {a.rounds} rounds of 12 plans on training curves, then 4 candidates "
          "x 12 plans on validation curves; about 10-30 s per round on one core",
          flush=True)
    t0 = time.perf_counter()
    studies = _studies(out, tuned_params, space, a.seed)
    _search(studies, space, tuned_params, PlanObjective(base, "train", seed=a.seed), a.rounds,
            t0)
    val = PlanObjective(base, "validation", seed=a.seed)
    rows = []
    for label, params in _candidates(studies, tuned_params).items():
        v = val(controller_of(params))
        rows.append({"candidate": label, "validation": v.score, "feasible": v.feasible,
                     "reason": v.reason, "band_axis": v.band_axis.tolist(),
                     "bands": val.bands, "gains": PER_AXIS.gains_from_params(params)})
        print(f"  {label}: validation with a plan {v.score:.3f} over the tuned base alone; "
              f"worst band and axis {np.max(v.band_axis):.3f} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    # every band and axis at most the tuned base alone, or the tuned gains with their plan
    # (about 1.0 on the slow bands, where both are the noise's), with SLACK for the noise
    limit = SLACK * np.maximum(1.0, np.array(rows[0]["band_axis"]))
    ok = [r for r in rows if r["feasible"] and np.all(np.array(r["band_axis"]) <= limit)]
    chosen = min(ok, key=lambda r: r["validation"]) if ok else rows[0]
    record = {"gains": {"smc_ndo": chosen["gains"]},
              "made_by": {"command": "python benchmarks/ship_plan_gains.py " + " ".join(
                  sys.argv[1:] if argv is None else argv), "rounds": a.rounds,
                  "seed": a.seed},
              "candidate": chosen["candidate"], "validation_score": chosen["validation"],
              "tuned_validation_score": rows[0]["validation"],
              "what": "SMC-NDO gains for a plan in place (tuning.plan_loop); validation: "
                      "true RMSE with a plan over the tuned base alone"}
    (out / "gains.json").write_text(json.dumps(record, indent=1))
    summary = {"candidates": rows, "chosen": chosen["candidate"],
               "rounds": [{"axis": ax, "trials": [{"number": t.number, "value": t.value,
                                                   **t.user_attrs} for t in _complete(s)]}
                          for ax, s in zip(AXES, studies, strict=True)],
               "time_s": time.perf_counter() - t0}
    (out / "plan_loop.json").write_text(json.dumps(summary, indent=1))
    _figure(summary, out / "plan_loop.png")
    _report(summary, Path(a.report))
    print(f"chose {chosen['candidate']}: validation {chosen['validation']:.3f} (the tuned "
          f"gains: {rows[0]['validation']:.3f}); wrote {out / 'gains.json'}")
    return 0


def _report(summary: dict, path: Path) -> None:
    """Write the page and its figure (``docs/figures/plan_loop.png``).

    The page: the candidates' validation per band and axis, and the chosen gains.
    """
    _figure(summary, path.parent.parent / "figures" / "plan_loop.png")
    rows = summary["candidates"]
    bands = rows[0]["bands"]
    n = min(len(r["trials"]) for r in summary["rounds"])
    lines = ["# The loop for a plan", "",
             f"Written by `python benchmarks/ship_plan_gains.py` ({n} rounds; its docstring "
             "says what runs). Validation: true-pose RMSE with a plan learned in each "
             "validation plant's noise-free copy, over the tuned base alone on the same run, "
             "per speed band (mean over curves and plants) and axis Z / θx / θy.", "",
             "| candidate | score | " + " | ".join(bands) + " |",
             "|---|---|" + "---|" * len(bands)]
    for r in rows:
        cells = [" / ".join(f"{v:.2f}" for v in ba) for ba in r["band_axis"]]
        lines.append(f"| {r['candidate']} | {r['validation']:.3f} | " + " | ".join(cells) + " |")
    ch = next(r for r in rows if r["candidate"] == summary["chosen"])
    lines += ["", f"Chosen: **{summary['chosen']}** (validation {ch['validation']:.3f}). Its "
              "gains per axis (Z, θx, θy):", "", "| gain | Z | θx | θy |", "|---|---|---|---|"]
    for k, v in ch["gains"].items():
        lines.append(f"| {k} | " + " | ".join(f"{x:.4g}" for x in v) + " |")
    lines += ["", "![search and candidates](../figures/plan_loop.png)", ""]
    path.write_text("\n".join(lines))


def _figure(summary: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.5, 3.8))
    for r in summary["rounds"]:
        v = np.array([t["value"] for t in r["trials"]])
        (line,) = a1.plot(np.minimum.accumulate(v), label=f"{r['axis']} best so far")
        a1.plot(np.where(v < INFEASIBLE, v, np.nan), ".", ms=3, alpha=0.5,
                color=line.get_color())
    a1.axhline(1.0, color="grey", lw=0.8)
    a1.set_yscale("log")
    a1.set_xlabel("round")
    a1.set_ylabel("training: error with a plan / tuned base alone")
    a1.set_title("the search, per axis (round 0: the tuned gains)")
    a1.legend(fontsize=7)
    rows = summary["candidates"]
    x = np.arange(len(rows[0]["bands"]))
    for r in rows:
        a2.plot(x, np.mean(r["band_axis"], axis=1), "o-", label=r["candidate"])
    a2.axhline(1.0, color="grey", lw=0.8)
    a2.set_yscale("log")
    a2.set_xticks(x, rows[0]["bands"], rotation=30, fontsize=8)
    a2.set_ylabel("validation: error with a plan / tuned base alone")
    a2.set_title(f"candidates per band (chosen: {summary['chosen']})")
    a2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
