"""Tests of the Optuna gain tuner (tuning/, baselines.evaluate, ztt tune / ztt compare)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from baselines import SMCNDOGains, make_controller, simulate  # noqa: E402
from baselines.evaluate import aggregate, evaluate, paper_baseline, relative_scores  # noqa: E402
from baselines.gains_file import read_gains_file  # noqa: E402
from tuning.choice import choose  # noqa: E402
from tuning.objective import Band, Objective, Stopped, reference_set  # noqa: E402
from tuning.space import default_space, parse_bounds  # noqa: E402
from tuning.storage import open_storage  # noqa: E402
from tuning.study import (  # noqa: E402
    WORKERS_ATTR,
    TuneConfig,
    counted_trials,
    run_worker,
    worker_seed,
)
from ztt.cli import main  # noqa: E402
from ztt_env.protocol import random_references, training_plants  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
#: A tiny, fast study: one short curve per band on two plants.
TINY = ["--references", "2", "--plants", "2", "--validation", "2", "--validation-plants", "2",
        "--top-k", "2", "--no-figures", "--no-progress"]


def _tiny_set(split: str = "train", n_refs: int = 2, n_plants: int = 2, seed: int = 0):
    return reference_set(split, n_refs, n_plants, seed, duration=0.2, lead_in=0.05, dwell=0.05)


# ----------------------------------------------------------------- search space
def test_space_names_roundtrip_and_paper_inside():
    sp = default_space("smc_ndo")
    assert len(sp.param_names()) == 18 and "l_theta_y" in sp.param_names()
    paper = sp.paper_gains()
    params = sp.params_from_gains(paper)
    assert SMCNDOGains(**sp.gains_from_params(params)) == paper
    shared = default_space("smc_ndo", shared=True)
    assert shared.param_names() == ["lambda_p", "lambda_i", "lambda_d", "a1", "a2", "l"]
    for name, d in sp.distributions().items():  # every gain spanning decades is log-uniform
        assert d.log and d.high / d.low >= 100, name
    assert default_space("pid").distributions()["kd_Z"].log is False  # kd from 0 (the paper's)


@pytest.mark.parametrize("bounds, match", [
    ({"l": (100.0, 10.0)}, "is empty"),
    ({"l": (0.0, 10.0)}, "must be > 0"),
    ({"l": (200.0, 1e3)}, "exclude the paper's l=100"),
    ({"nope": (1.0, 2.0)}, "unknown smc_ndo gain 'nope'"),
])
def test_bad_bounds(bounds, match):
    with pytest.raises(ValueError, match=match):
        default_space("smc_ndo", bounds=bounds)


def test_parse_bounds():
    assert parse_bounds("l=10:1e4, a1=0.1:10") == {"l": (10.0, 1e4), "a1": (0.1, 10.0)}
    with pytest.raises(ValueError, match="NAME=LOW:HIGH"):
        parse_bounds("l=10")


# ------------------------------------------------------------ batched evaluation
def test_evaluate_matches_recorded_runs():
    """Each batch member equals simulate() of that run, checked with numpy on its arrays."""
    refs = random_references("train", [3, 4], duration=0.15, lead_in=0.05, dwell=0.02,
                             max_freq=5.0)
    plants = training_plants(2, seed=1)
    gains = [SMCNDOGains.paper(), SMCNDOGains(l=[800.0, 600.0, 400.0])]
    ctrls = [make_controller("smc_ndo", g) for g in gains]
    seeds = np.array([[11, 12], [13, 14]])
    ev = evaluate(ctrls, refs, plants, seeds, chattering=True)
    for g, c in enumerate(ctrls):
        for i, ref in enumerate(refs):
            for j, p in enumerate(plants):
                run = simulate(ref, c, p, seed=int(seeds[i, j]))
                w = slice(ref.metric_start, None)
                e = run.q_true[w] - ref.pos[w]
                np.testing.assert_allclose(ev.rmse_true[g, i, j], np.sqrt(np.mean(e**2, 0)),
                                           rtol=1e-12)
                em = run.q_meas[w] - ref.pos[w]
                np.testing.assert_allclose(ev.rmse_measured[g, i, j],
                                           np.sqrt(np.mean(em**2, 0)), rtol=1e-12)
                np.testing.assert_allclose(ev.effort_rms[g, i, j],
                                           np.sqrt(np.mean(run.effort[w] ** 2, 0)), rtol=1e-12)
                du = np.diff(run.effort[w], axis=0)
                np.testing.assert_allclose(ev.chattering[g, i, j], np.sqrt(np.mean(du**2, 0)),
                                           rtol=1e-10)
                assert ev.saturation_count[g, i, j] == np.count_nonzero(run.flags[w] & 1)
    assert ev.feasible.all()


def test_paper_gains_score_exactly_one_and_cvar():
    """Same runs (same noise seeds) as the denominator: the ratio is 1 up to rounding.

    The paper's gains run bit-identically to the baseline, so every per-axis ratio
    is exactly 1.0; averaging 3 axes and a few runs of ones rounds to 1.0 within
    a few ulp (tolerance 1e-12, far above 1e-16 x the number of terms).
    """
    rs = _tiny_set()
    base = paper_baseline(rs.references, rs.plants, rs.noise_seeds)
    ev = evaluate([make_controller("smc_ndo")], rs.references, rs.plants, rs.noise_seeds)
    np.testing.assert_allclose(relative_scores(ev, base), 1.0, rtol=0, atol=1e-12)
    per_plant = np.array([[1.0, 3.0, 2.0, 8.0]])
    assert aggregate(per_plant)[0] == pytest.approx(3.5)
    assert aggregate(per_plant, 0.5)[0] == pytest.approx(5.5)  # mean of the 2 worst (8, 3)
    assert aggregate(per_plant, 0.25)[0] == pytest.approx(8.0)


def test_objective_deterministic_for_a_seed():
    sp = default_space("smc_ndo")
    p = sp.params_from_gains(SMCNDOGains(l=[500.0, 700.0, 900.0]))
    a = Objective(sp, _tiny_set(seed=3))([p])[0]
    b = Objective(sp, _tiny_set(seed=3))([p])[0]
    c = Objective(sp, _tiny_set(seed=4))([p])[0]
    assert a.score == b.score and np.array_equal(a.per_plant, b.per_plant)
    assert c.score != a.score  # another seed: other curves, plants and noise


def test_infeasible_gains_are_flagged_with_reason():
    """l/m dt > 2 makes the observer's forward Euler unstable (θy: m = 0.69, l = 2e4)."""
    sp = default_space("smc_ndo")
    bad = sp.params_from_gains(SMCNDOGains(l=[100.0, 100.0, 2e4]))
    out = Objective(sp, _tiny_set())([bad])[0]
    assert not out.feasible and "diverged" in out.reason and out.constraints[0] > 0


# --------------------------------------------------------------------- studies
def _cfg(**kw) -> TuneConfig:
    base = dict(n_trials=10, n_references=2, n_plants=2, n_validation=2, n_validation_plants=2,
                top_k=3, batch=4)
    base.update(kw)
    return TuneConfig(**base)


def _tiny_objective(cfg: TuneConfig) -> Objective:
    rs = reference_set("train", cfg.n_references, cfg.n_plants, cfg.seed, duration=0.2,
                       lead_in=0.05, dwell=0.05)
    return Objective(cfg.space(), rs, cfg.cvar_alpha,
                     chattering=cfg.multi_objective == "chattering")


@pytest.mark.parametrize("sampler", ["tpe", "gp", "cmaes", "random"])
def test_study_trial0_is_paper_and_counts_exact(tmp_path, sampler):
    cfg = _cfg(sampler=sampler)
    h = open_storage(None, tmp_path)
    run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    study = optuna.load_study(study_name="s", storage=h.storage)
    trials = study.get_trials()
    assert [t.number for t in trials] == list(range(10)) and counted_trials(study) == 10
    t0 = trials[0]
    assert t0.user_attrs.get("paper") and t0.params == cfg.space().params_from_gains(
        cfg.space().paper_gains())
    assert t0.value == pytest.approx(1.0, abs=1e-12)  # see test_paper_gains_score_exactly_one
    choice = choose(cfg, study, _tiny_set("validation"))
    assert choice.paper_validation_score == pytest.approx(1.0, abs=1e-12)
    assert choice.validation_score <= 1.0 + 1e-12  # the paper is a candidate


def test_cmaes_records_infeasible_as_failed_with_reason(tmp_path):
    cfg = _cfg(sampler="cmaes", n_trials=3, batch=3, bounds={"l": (10.0, 3e4)})
    h = open_storage(None, tmp_path)
    from tuning.study import create_or_load

    study = create_or_load(cfg, h, "s")
    bad = cfg.space().params_from_gains(SMCNDOGains(l=[100.0, 100.0, 2.5e4]))
    study.enqueue_trial(bad)
    run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    failed = [t for t in study.get_trials() if t.state == optuna.trial.TrialState.FAIL]
    assert failed and "diverged" in failed[0].user_attrs["reason"]["why"]
    assert counted_trials(study) == 3  # an infeasible failure counts as a finished trial


def test_wilcoxon_pruner_reports_per_plant(tmp_path):
    cfg = _cfg(n_plants=3, pruner="wilcoxon", n_trials=12)
    h = open_storage(None, tmp_path)
    run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    study = optuna.load_study(study_name="s", storage=h.storage)
    done = [t for t in study.get_trials() if t.state == optuna.trial.TrialState.COMPLETE]
    assert all(sorted(t.intermediate_values) == [0, 1, 2] for t in done)
    for t in done:  # the final mean score is the mean of the per-plant reports
        assert t.value == pytest.approx(np.mean(list(t.intermediate_values.values())))
    assert counted_trials(study) == 12


def test_multi_objective_pareto_front(tmp_path):
    cfg = _cfg(multi_objective="effort", sampler="nsga2", n_trials=12)
    h = open_storage(None, tmp_path)
    run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    study = optuna.load_study(study_name="s", storage=h.storage)
    choice = choose(cfg, study, _tiny_set("validation"))
    front = np.array([p["values"] for p in choice.pareto])
    allv = np.array([t.values for t in study.get_trials()
                     if t.state == optuna.trial.TrialState.COMPLETE
                     and all(v <= 0 for v in t.constraints.values())])
    for v in front:  # no feasible trial dominates a front member (checked by brute force)
        assert not np.any(np.all(allv <= v, axis=1) & np.any(allv < v, axis=1))
    paper = [t for t in study.get_trials() if t.user_attrs.get("paper")][0]
    assert paper.values[1] == pytest.approx(1.0, abs=1e-12)  # effort relative to the paper's


def test_band_limit_keeps_the_choice_nowhere_worse_than_the_paper(tmp_path):
    """With ``band_limit`` a candidate whose mean ratio on one validation band and axis
    exceeds the limit is not chosen; the paper's trial (1.0 everywhere) passes a limit of 1."""
    import dataclasses

    cfg = _cfg(n_trials=12, top_k=11, band_limit=None)
    h = open_storage(None, tmp_path)
    run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    study = optuna.load_study(study_name="s", storage=h.storage)
    val = _tiny_set("validation")
    free = choose(cfg, study, val)
    assert all(c["within_band_limit"] for c in free.candidates)
    limited = choose(dataclasses.replace(cfg, band_limit=1.0), study, val)
    rows = {c["number"]: c for c in limited.candidates}
    assert rows[limited.trial_number]["worst_band_axis"] <= 1.0
    paper = next(c for c in limited.candidates if c["paper"])
    assert paper["worst_band_axis"] == 1.0 and paper["within_band_limit"]
    assert all(not c["within_band_limit"] for c in limited.candidates
               if c["validation_feasible"] and c["validation_score"] < limited.validation_score)
    with pytest.raises(ValueError, match="within --band-limit 0.001"):
        choose(dataclasses.replace(cfg, band_limit=1e-3), study, val)
    with pytest.raises(ValueError, match="band_limit"):
        _cfg(band_limit=0.0)


def _random_params(space, n: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [{k: float(np.exp(rng.uniform(np.log(d.low), np.log(d.high)))) for k, d in
             space.distributions().items()} for _ in range(n)]


def test_bounded_scores_equal_the_full_scores_and_stops_only_what_cannot_win():
    """Stage by stage, a gain set that runs every stage gets the unstaged outcome bit for
    bit (runs are independent); a stopped one's lower bound is below its full score, and
    it is stopped only if its full score is above the threshold (the bound's theory)."""
    rs = reference_set("train", 6, 2, 0, duration=0.2, lead_in=0.05, dwell=0.05)
    sp = default_space("smc_ndo")
    obj = Objective(sp, rs)
    params = _random_params(sp, 7, 1) + [sp.params_from_gains(sp.paper_gains())]
    full = obj(params)
    for a, b in zip(full, obj.bounded(params, None), strict=True):
        assert (a.score, a.constraints, a.effort, a.reason) == (b.score, b.constraints,
                                                                b.effort, b.reason)
        assert np.array_equal(a.per_plant, b.per_plant)
        assert np.array_equal(a.band_axis, b.band_axis, equal_nan=True)
    thr = float(np.median([o.score for o in full]))
    staged = obj.bounded(params, thr, stop_infeasible=True)
    stopped = [(o, s) for o, s in zip(full, staged, strict=True) if isinstance(s, Stopped)]
    assert stopped and len(stopped) < len(params)
    for o, s in stopped:
        assert s.lower_bound <= o.score and s.runs < 12
        assert (s.why == "bound" and o.score > thr) or (s.why == "infeasible"
                                                        and not o.feasible)
    for o, s in zip(full, staged, strict=True):
        if not isinstance(s, Stopped):
            assert s.score == o.score
    po = obj.paper_outcome()  # from the baseline's own runs: what scoring them gives
    assert po.score == full[-1].score == 1.0 and np.array_equal(po.per_plant,
                                                               full[-1].per_plant)


def test_bound_pruning_keeps_the_trials_and_the_choice(tmp_path):
    """The same TPE study with ``--pruner bound`` and ``none``: every trial's parameters
    and the chosen trial are the same (the pruner's claim), and some trials stopped."""
    import dataclasses

    cfg = _cfg(n_trials=72, n_references=6, top_k=3, batch=4, band_limit=None)
    runs = {}
    for pruner in ("bound", "none"):
        c = dataclasses.replace(cfg, pruner=pruner)
        h = open_storage(None, tmp_path / pruner)
        st = run_worker(c, h, "s", objective=_tiny_objective(c))
        study = optuna.load_study(study_name="s", storage=h.storage)
        runs[pruner] = (st, study, choose(c, study, _tiny_set("validation", n_refs=6)))
    (sb, bound, cb), (sn, none, cn) = runs["bound"], runs["none"]
    assert sb.pruned > 0 and sn.pruned == 0
    assert [t.params for t in bound.get_trials()] == [t.params for t in none.get_trials()]
    assert (cb.trial_number, cb.validation_score) == (cn.trial_number, cn.validation_score)
    states = {t.number: t.state for t in none.get_trials()}
    ranked = sorted((t.value, t.number) for t in none.get_trials()
                    if t.state == optuna.trial.TrialState.COMPLETE and t.constraints
                    and all(v <= 0 for v in t.constraints.values()))
    best25 = {n for _, n in ranked[:25]}
    for t in bound.get_trials(states=(optuna.trial.TrialState.PRUNED,)):
        assert t.number not in best25 and states[t.number].is_finished()
        e = t.user_attrs["eval"]
        assert e["lower_bound"] > e["threshold"] or e["stopped"] == "infeasible"


def test_staged_choice_is_the_full_choice(tmp_path):
    """choose() stops candidates early; a full re-scoring of every candidate (numpy on
    the plain objective) picks the same trial with the same score."""
    cfg = _cfg(n_trials=30, n_references=6, top_k=20, pruner="none")
    h = open_storage(None, tmp_path)
    run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    study = optuna.load_study(study_name="s", storage=h.storage)
    val = _tiny_set("validation", n_refs=6, n_plants=3)
    for limit in (None, 1.0, 2.0):
        import dataclasses

        c = dataclasses.replace(cfg, band_limit=limit)
        got = choose(c, study, val)
        cands = sorted((t for t in study.get_trials()
                        if t.state == optuna.trial.TrialState.COMPLETE
                        and all(v <= 0 for v in t.constraints.values())),
                       key=lambda t: t.value)[:c.top_k]
        outs = Objective(c.space(), val)([t.params for t in cands])
        ok = [(o.score, k) for k, o in enumerate(outs) if o.feasible and (
            limit is None or np.nanmax(o.band_axis) <= limit)]
        if not any(t.user_attrs.get("paper") for t in cands):
            ok.append((1.0, len(cands)))
            cands.append(study.get_trials()[0])
        score, k = min(ok)
        assert (got.trial_number, got.validation_score) == (cands[k].number, score)
        for row in got.candidates:  # a stopped candidate's bound is below its full score
            if row.get("stopped"):
                full = outs[[t.number for t in cands].index(row["number"])]
                assert row["validation_lower_bound"] <= full.score


def test_two_evaluation_processes_make_the_same_study(tmp_path):
    """``--eval-processes 2``: each stage's plants shared over two processes; every trial's
    parameters, values and state, and the choice, are those of one process."""
    import dataclasses

    cfg = _cfg(n_trials=40, n_references=6, n_plants=3, top_k=3)
    got = {}
    for n in (1, 2):
        c = dataclasses.replace(cfg, eval_processes=n)
        rs = reference_set("train", 6, 3, 0, duration=0.2, lead_in=0.05, dwell=0.05)
        obj = Objective(c.space(), rs, processes=n)
        h = open_storage(None, tmp_path / str(n))
        st = run_worker(c, h, "s", objective=obj)
        obj.close()
        study = optuna.load_study(study_name="s", storage=h.storage)
        ch = choose(c, study, _tiny_set("validation", n_refs=6, n_plants=3))
        got[n] = ([(t.params, t.values, t.state) for t in study.get_trials()], st.pruned,
                  ch.trial_number, ch.validation_score)
    assert got[1] == got[2] and got[1][1] > 0


def test_the_terminal_and_the_history_say_when_the_paper_is_chosen(tmp_path, capsys):
    """One trial (the paper's gains): the choice is the paper's, and the run says so in
    the terminal and in study.md; history.png stars the chosen trial."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuning.report import _history

    out = tmp_path / "o"
    tiny = [a for a in TINY if a != "--no-figures"]
    assert main(["tune", "smc_ndo", "--n-trials", "1", *tiny, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "the chosen trial #0 is the paper's own gains" in err
    assert "chosen trial is the paper's own gains" in (out / "study.md").read_text()
    assert (out / "history.png").is_file()
    study = optuna.load_study(study_name="ztt-smc_ndo", storage=open_storage(None, out).storage)
    ax = _history(study, plt, chosen=0, paper_chosen=True)
    labels = ax.get_legend_handles_labels()[1]
    assert "chosen on validation (trial 0, the paper's gains)" in labels
    plt.close("all")


def test_pruner_defaults_and_refusals():
    import dataclasses

    assert TuneConfig().pruning == "bound" and TuneConfig(sampler="random").pruning == "bound"
    assert TuneConfig(sampler="cmaes").pruning == "none"
    assert TuneConfig(sampler="gp").pruning == "none"
    assert TuneConfig(multi_objective="effort", sampler="nsga2").pruning == "none"
    assert dataclasses.replace(TuneConfig(), sampler="gp").pruning == "none"  # not sticky
    assert TuneConfig().identity()["pruner"] == TuneConfig(pruner="bound").identity()["pruner"]
    with pytest.raises(ValueError, match="'bound' would hide stopped trials from the cmaes"):
        TuneConfig(sampler="cmaes", pruner="bound")


def test_study_with_other_options_is_refused(tmp_path):
    h = open_storage(None, tmp_path)
    cfg = _cfg(n_trials=1)
    run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    with pytest.raises(ValueError, match="made with other options"):
        run_worker(_cfg(n_trials=1, seed=5), h, "s", objective=_tiny_objective(cfg))


# ----------------------------------------------------------------- the CLI
@pytest.mark.parametrize("argv, match", [
    (["tune", "smc_ndo", "--bounds", "l=100:10"], "bounds of l"),
    (["tune", "lqr"], "CONTROLLER: 'lqr' is not allowed"),
    (["tune", "smc_ndo", "--sampler", "annealing"], "--sampler: 'annealing' is not allowed"),
    (["tune", "smc_ndo", "--storage", "mysql+nothing"], "malformed storage URL"),
    (["tune", "smc_ndo", "--storage", "sqlite://nofile"], "malformed storage URL"),
    (["tune", "smc_ndo", "--storage", "postgresql://ztt@127.0.0.1:1/ztt"],
     "cannot open storage"),
])
def test_cli_errors_are_one_line(tmp_path, capsys, argv, match):
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ztt: error: ") and match in err[0], err


def test_cli_tune_writes_bench_gains(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["tune", "smc_ndo", "--n-trials", "6", "--batch", "3", *TINY,
                 "--out", str(out)]) == 0
    meta = json.loads((out / "gains.json").read_text())["study"]
    name, gains = read_gains_file(out / "gains.json")  # the ztt bench --gains format
    assert name == "smc_ndo" and gains == SMCNDOGains.from_dict(meta["gains"])
    assert meta["scores"]["paper_train"] == pytest.approx(1.0, abs=1e-12)
    assert meta["n_trials_counted"] == 6 and (out / "study.md").is_file()
    # a rerun with more trials resumes the same study
    assert main(["tune", "smc_ndo", "--n-trials", "9", "--batch", "3", *TINY,
                 "--out", str(out)]) == 0
    study = optuna.load_study(study_name="ztt-smc_ndo",
                              storage=open_storage(None, out).storage)
    assert [t.number for t in study.get_trials()] == list(range(9))


# A worker that has imported everything and waits for one line on stdin before it runs
# ``ztt`` with its arguments: the two workers of a study then start their trials together.
_AT_BARRIER = ("import sys; import optuna, baselines, tuning.study, ztt.cli as cli; "
               "print('ready', flush=True); sys.stdin.readline(); "
               "sys.exit(cli.main(sys.argv[1:]))")


def _spawn(args: list[str], at_barrier: bool = False, **kw) -> subprocess.Popen:
    """Run ``ztt *args`` in a subprocess; ``at_barrier``: as :data:`_AT_BARRIER` does."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    program = [PY, "-c", _AT_BARRIER] if at_barrier else [PY, "-m", "ztt.cli"]
    return subprocess.Popen([*program, *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _two_workers(storage: str, tmp_path: Path, n: int = 40, sampler: str = "random",
                 study: str = "two", warm: bool = True) -> None:
    """Two ``ztt tune`` processes, the same command and ``--seed 0``, on one study.

    40 trials of 6 curves x 6 plants: about 2 s of work in all, so the two processes
    overlap once both have started. Started alike, they still did not always overlap:
    on an empty numba cache a worker compiles for longer than that (seen once in CI),
    and under load one process's start-up (imports) outlasted the other's 40 trials
    of 2 x 2 (seen once in CI). So one worker of a throwaway study compiles first
    (``warm``), and each worker waits, with its imports done, until both are ready.
    """
    if warm:
        w = _spawn(["tune", "smc_ndo", "--n-trials", "1", "--batch", "1", "--sampler",
                    "random", "--storage", str(tmp_path / "warm.journal"), *TINY,
                    "--seed", "0", "--out", str(tmp_path / "warm")])
        _, err = w.communicate(timeout=240)
        assert w.returncode == 0, err[-2000:]
    procs = [_spawn(["tune", "smc_ndo", "--n-trials", str(n), "--batch", "1", "--sampler",
                     sampler, "--storage", storage, "--study-name", study, *TINY,
                     "--references", "6", "--plants", "6", "--seed", "0",
                     "--out", str(tmp_path / f"{study}-w{i}")], at_barrier=True,
                    stdin=subprocess.PIPE)
             for i in range(2)]
    for p in procs:
        line = p.stdout.readline()
        assert line.strip() == "ready", (line, p.stderr.read()[-2000:] if p.poll() else "")
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    for p in procs:
        _, err = p.communicate(timeout=240)
        assert p.returncode == 0, err[-2000:]


def _check_exact(storage: object, n: int, study_name: str = "two") -> None:
    study = optuna.load_study(study_name=study_name, storage=storage)
    trials = study.get_trials()
    numbers = [t.number for t in trials]
    assert sorted(numbers) == list(range(n))  # exactly n, none duplicated, none lost
    assert all(t.state.is_finished() for t in trials)
    assert sum(bool(t.user_attrs.get("paper")) for t in trials) == 1
    workers = {t.user_attrs["worker"]["pid"] for t in trials}
    assert len(workers) == 2  # both processes ran trials


def _params_key(params: dict) -> tuple:
    return tuple(sorted(params.items()))


def _check_workers_differ(storage: object, study_name: str = "two") -> dict[int, list[dict]]:
    """Every completed trial's parameter set distinct; each process its own worker number.

    Returns each worker number's non-paper trials' parameters, in trial order.
    """
    study = optuna.load_study(study_name=study_name, storage=storage)
    done = [t for t in study.get_trials() if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == len(study.get_trials())  # nothing pruned, failed or lost here
    keys = [_params_key(t.params) for t in done]
    assert len(set(keys)) == len(keys), f"{len(set(keys))} distinct of {len(keys)}"
    owners = {(t.user_attrs["worker"]["pid"], t.user_attrs["worker"]["index"]) for t in done}
    assert sorted(k for _, k in owners) == [0, 1]  # one number per process, 0 and 1
    assert study.user_attrs[WORKERS_ATTR] == 2  # the parent processes joined no study
    for t in done:
        w = t.user_attrs["worker"]
        assert w["sampler_seed"] == worker_seed(0, w["index"])
    per_worker: dict[int, list[dict]] = {0: [], 1: []}
    for t in sorted(done, key=lambda t: t.number):
        if not t.user_attrs.get("paper"):
            per_worker[t.user_attrs["worker"]["index"]].append(t.params)
    return per_worker


def _check_reproduces(per_worker: dict[int, list[dict]], tmp_path: Path) -> None:
    """Worker k's trials are a function of (seed, k): a one-process rerun draws them again.

    A fresh study run by one worker (it joins as worker 0, as every one-worker study
    does) draws worker 0's trials; a rerun resuming it joins as worker 1 and draws
    worker 1's. The random sampler ignores the scores, so a smaller objective serves.
    """
    h = open_storage(str(tmp_path / "again.journal"), tmp_path)
    n0, n1 = len(per_worker[0]), len(per_worker[1])
    total = 1
    for k, n in ((0, n0), (1, n1)):
        total += n
        cfg = _cfg(sampler="random", seed=0, n_trials=total, batch=4)
        st = run_worker(cfg, h, "again", objective=_tiny_objective(cfg))
        assert st.worker == k and st.sampler_seed == worker_seed(0, k)
        study = optuna.load_study(study_name="again", storage=h.storage)
        mine = [t.params for t in study.get_trials()
                if t.user_attrs["worker"]["index"] == k and not t.user_attrs.get("paper")]
        assert mine == per_worker[k], f"worker {k}'s trials differ in a rerun"


def test_two_workers_on_one_journal_file(tmp_path):
    path = tmp_path / "shared.journal"
    _two_workers(str(path), tmp_path)
    storage = open_storage(str(path), tmp_path).storage
    _check_exact(storage, 40)
    _check_reproduces(_check_workers_differ(storage), tmp_path)


@pytest.mark.slow  # ~40 s: a PostgreSQL server and two pairs of worker processes
def test_two_workers_on_postgresql(tmp_path):
    pgserver = pytest.importorskip("pgserver", reason="pgserver is not installed")
    try:
        srv = pgserver.get_server(str(tmp_path / "pg"), cleanup_mode="stop")
        uri = srv.get_uri()
    except Exception as exc:  # noqa: BLE001 - any failure to start is a skip
        pytest.skip(f"pgserver could not start a PostgreSQL server here: {exc}")
    try:
        _two_workers(uri, tmp_path)
        storage = open_storage(uri, tmp_path).storage
        _check_exact(storage, 40)
        _check_reproduces(_check_workers_differ(storage), tmp_path)
        # TPE, the default: its first 10 trials are random startup draws from its seed
        _two_workers(uri, tmp_path, n=15, sampler="tpe", study="tpe", warm=False)
        _check_exact(storage, 15, "tpe")
        _check_workers_differ(storage, "tpe")
    finally:
        srv.cleanup()


def test_workers_option_runs_workers_of_their_own(tmp_path):
    """``--workers 2``: each process joins as a worker of its own; no trial repeated."""
    out = tmp_path / "o"
    assert main(["tune", "smc_ndo", "--workers", "2", "--n-trials", "12", "--batch", "1",
                 "--sampler", "random", *TINY, "--out", str(out)]) == 0
    study = optuna.load_study(study_name="ztt-smc_ndo", storage=open_storage(None, out).storage)
    trials = study.get_trials()
    assert counted_trials(study) == 12 and study.user_attrs[WORKERS_ATTR] == 2
    assert len({_params_key(t.params) for t in trials}) == 12
    owners = {t.user_attrs["worker"]["pid"]: t.user_attrs["worker"]["index"] for t in trials}
    assert set(owners.values()) <= {0, 1} and len(set(owners.values())) == len(owners)


def test_worker_seed_streams():
    """Worker 0 samples from the study seed; the others from SeedSequence child streams."""
    from tuning.study import MAX_SEED

    for seed in (0, 1, 12345, MAX_SEED):
        assert worker_seed(seed, 0) == seed  # a one-worker study samples as it always did
        seeds = [worker_seed(seed, k) for k in range(1000)]
        assert len(set(seeds)) == 1000 and all(0 <= s <= MAX_SEED for s in seeds)
        assert seeds == [worker_seed(seed, k) for k in range(1000)]  # a function of (seed, k)
    assert worker_seed(0, 1) != worker_seed(1, 0)  # not seed + k: studies do not share streams
    assert worker_seed(0, 1) == int(np.random.SeedSequence(0, spawn_key=(1,)).generate_state(1)[0])
    for args, match in [((-1, 0), "seed=-1 must be an integer in"),
                        ((MAX_SEED + 1, 0), "seed=4294967296 must be an integer in"),
                        ((0, -1), "worker=-1 must be an integer >= 0")]:
        with pytest.raises(ValueError, match=match):
            worker_seed(*args)


def test_a_rerun_joins_as_a_new_worker(tmp_path):
    """Resuming a study is a new worker: it does not redraw the first run's trials."""
    h = open_storage(None, tmp_path)
    cfg = _cfg(sampler="random", n_trials=6)
    first = run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    cfg = _cfg(sampler="random", n_trials=12)
    second = run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    assert (first.worker, second.worker) == (0, 1)
    assert (first.sampler_seed, second.sampler_seed) == (cfg.seed, worker_seed(cfg.seed, 1))
    study = optuna.load_study(study_name="s", storage=h.storage)
    trials = study.get_trials()
    assert [t.user_attrs["worker"]["index"] for t in trials] == [0] * 6 + [1] * 6
    assert len({_params_key(t.params) for t in trials}) == 12
    # a pinned sampler seed (a benchmark varying it on one training set) is still a worker
    third = run_worker(_cfg(sampler="random", n_trials=13), h, "s",
                       objective=_tiny_objective(cfg), sampler_seed=7)
    assert (third.worker, third.sampler_seed) == (2, 7)
    assert study.get_trials()[-1].user_attrs["worker"]["sampler_seed"] == 7


def test_a_trial_whose_worker_died_before_owning_it_is_failed(tmp_path):
    """Killed between ``ask`` and writing its owner: the next worker fails it, not counts it."""
    handle = open_storage(None, tmp_path)
    study = optuna.create_study(study_name="s", storage=handle.storage)
    orphan = study.ask()  # RUNNING, no owner: what a SIGKILL right after ask leaves
    assert counted_trials(study) == 1
    with handle.lock("s"):
        handle.fail_stale(study)
    t = study.get_trials()[orphan.number]
    assert t.state == optuna.trial.TrialState.FAIL
    assert "exited" in t.user_attrs["reason"]["why"]
    assert counted_trials(study) == 0  # lost, so it no longer counts towards --n-trials


def test_killed_study_resumes(tmp_path):
    """SIGKILL a worker mid-study; a rerun keeps its trials and completes the rest."""
    out = tmp_path / "o"
    args = ["tune", "smc_ndo", "--n-trials", "60", "--sampler", "random", *TINY,
            "--out", str(out)]
    p = _spawn([*args, "--batch", "1"])
    storage = None
    deadline = time.time() + 120
    n_done = 0
    while time.time() < deadline and p.poll() is None:
        time.sleep(0.3)
        if (out / "study.journal").exists():
            storage = storage or open_storage(None, out).storage
            try:
                study = optuna.load_study(study_name="ztt-smc_ndo", storage=storage)
            except KeyError:
                continue
            n_done = sum(t.state.is_finished() for t in study.get_trials())
            if n_done >= 10:
                break
    assert p.poll() is None, "the study finished before it could be killed; make it longer"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    before = {t.number: t.params for t in optuna.load_study(
        study_name="ztt-smc_ndo", storage=open_storage(None, out).storage).get_trials()
        if t.state == optuna.trial.TrialState.COMPLETE}
    assert len(before) >= 10
    q = _spawn([*args, "--batch", "8"])  # the batch size is not part of the study
    _, err = q.communicate(timeout=240)
    assert q.returncode == 0, err[-2000:]
    study = optuna.load_study(study_name="ztt-smc_ndo", storage=open_storage(None, out).storage)
    after = {t.number: t for t in study.get_trials()}
    assert all(after[k].params == v for k, v in before.items())  # kept
    assert counted_trials(study) == 60
    lost = [t for t in after.values() if t.state == optuna.trial.TrialState.FAIL]
    assert all("exited" in t.user_attrs["reason"]["why"] for t in lost)  # the killed running one(s)
    assert len(lost) <= 1  # batch 1: at most the running trial is lost
    assert counted_trials(study) == sum(t.state.is_finished() for t in after.values()) - len(lost)


def test_band_options_reach_the_reference():
    rs = reference_set("train", 1, 1, 0, duration=0.2, bands=(Band(1.0, 2.0, 0.5, 0.5),))
    f = np.array(rs.references[0].info["frequencies_hz"])
    assert np.all((f >= 1.0) & (f <= 2.0))


# ------------------------------------------------------- checks before any file
@pytest.mark.parametrize("kw, match", [
    ({"cvar_alpha": 2.0}, r"cvar_alpha=2.0 must be a finite number in \(0, 1\]"),
    ({"cvar_alpha": 0.0}, r"cvar_alpha=0.0 must be a finite number in \(0, 1\]"),
    ({"seed": -1}, r"seed=-1 must be an integer in \[0, 4294967295\]"),
    ({"seed": 2**32}, r"seed=4294967296 must be an integer in \[0, 4294967295\]"),
    ({"n_plants": 1.5}, "n_plants=1.5 must be an integer >= 1"),
])
def test_tune_config_checks_every_option(kw, match):
    with pytest.raises(ValueError, match=match):
        TuneConfig(**kw)


@pytest.mark.parametrize("argv, match", [
    (["--cvar", "2"], "--cvar: '2' is not allowed; allowed: a finite number in (0, 1]"),
    (["--seed", "-1"], "--seed: -1 is not allowed; allowed: an integer in [0, 4294967295]"),
    (["--seed", str(2**32)],
     "--seed: 4294967296 is not allowed; allowed: an integer in [0, 4294967295]"),
    (["--workers", "0"], "--workers: 0 is not allowed; allowed: an integer >= 1"),
    (["--plants", "0"], "--plants: 0 is not allowed; allowed: an integer >= 1"),
    (["--sampler", "cmaes", "--pruner", "bound"],
     "--pruner: 'bound' would hide stopped trials from the cmaes sampler"),
])
def test_bad_option_leaves_no_study(tmp_path, capsys, argv, match):
    """A bad option is refused before the study exists: a corrected rerun is not blocked."""
    out = tmp_path / "o"
    assert main(["tune", "pid", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ztt: error: ") and match in err[0], err
    assert not (out / "study.journal").exists()


def test_cli_defaults_are_tune_config_defaults():
    import argparse

    from ztt.tune_command import add_parsers

    parser = argparse.ArgumentParser()
    add_parsers(parser.add_subparsers())
    args = parser.parse_args(["tune", "smc_ndo"])
    from ztt.tune_command import _config

    assert _config(args) == TuneConfig(controller="smc_ndo")


def _failing_worker(*args) -> None:  # a --workers child that fails (module level: spawn)
    raise ValueError("no such plant file 'x.json'")


def test_failing_worker_fails_the_run(tmp_path, capfd, monkeypatch):
    import ztt.tune_command as tc

    monkeypatch.setattr(tc, "_run_one_worker", _failing_worker)
    out = tmp_path / "o"
    assert main(["tune", "pid", "--workers", "2", "--n-trials", "4", *TINY,
                 "--out", str(out)]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    mine = [e for e in err if e.startswith("ztt: error: ")]
    assert len(mine) == 1 and "worker 0 exited with code 1" in mine[0] \
        and "worker 1 exited with code 1" in mine[0], err
    assert sum("worker 0: ValueError: no such plant file" in e for e in err) == 1, err
    assert not any("Traceback" in e for e in err), err
    assert not (out / "gains.json").exists()  # nothing chosen from a failed run


def test_failed_workers_rule():
    from ztt.tune_command import _failed_workers

    assert _failed_workers([0, 0], False) is None
    assert _failed_workers([0, -signal.SIGINT], True) is None  # Ctrl-C of the whole run
    assert _failed_workers([0, -signal.SIGKILL], True) == "worker 1 exited with code -9"
    assert _failed_workers([1, 0], False) == "worker 0 exited with code 1"


# ------------------------------------------------------------------ heartbeat
def test_heartbeat_batch_keeps_each_call_under_the_bound():
    from tuning.storage import _GRACE_S, MAX_CALL_S
    from tuning.study import heartbeat_batch

    assert MAX_CALL_S < _GRACE_S  # a call always ends inside the grace period
    assert heartbeat_batch(8, None) == 1  # nothing measured yet: one trial
    for per_trial in (1e-3, 0.5, 1.0, 3.0, 4.0, 9.9):
        n = heartbeat_batch(8, per_trial)
        assert 1 <= n <= 8 and n * per_trial <= MAX_CALL_S
        assert n == 8 or (n + 1) * per_trial > MAX_CALL_S  # the largest that fits
    assert heartbeat_batch(8, 60.0) == 1  # a trial longer than the bound still runs


def test_sqlite_worker_beats_and_finishes(tmp_path):
    """On a heartbeat storage the worker records beats and still asks exactly n trials."""
    h = open_storage(f"sqlite:///{tmp_path / 's.db'}", tmp_path)
    assert h.has_heartbeat and not open_storage(None, tmp_path).has_heartbeat
    cfg = _cfg(n_trials=5, batch=4, n_plants=2, pruner="median")
    run_worker(cfg, h, "s", objective=_tiny_objective(cfg))
    study = optuna.load_study(study_name="s", storage=h.storage)
    assert counted_trials(study) == 5 and all(t.state.is_finished() for t in study.get_trials())
    from optuna.storages._rdb import models

    with h._rdb.scoped_session() as session:  # every trial had a beat recorded
        beats = session.query(models.TrialHeartbeatModel).count()
    assert beats == 5


# ------------------------------------------------------------- atomic writer
def test_atomic_writer_mode_and_cleanup(tmp_path, monkeypatch):
    from ztt_env import files

    old = os.umask(0o022)
    try:
        p = files.write_text_atomic(tmp_path / "d" / "a.json", "x\n")
    finally:
        os.umask(old)
    assert p.read_text() == "x\n" and (p.stat().st_mode & 0o777) == 0o644  # not mkstemp's 0600

    def boom(*a):
        raise OSError("disk full")

    monkeypatch.setattr(files.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        files.write_text_atomic(tmp_path / "d" / "b.json", "y")
    assert sorted(q.name for q in (tmp_path / "d").iterdir()) == ["a.json"]  # no temp left
