"""Plans in many twins at once: each twin's plan is the plan it learns alone.

The batched planning (one compiled batch per trial, the Toeplitz normal equations of
the identification factored once for all twins by Cholesky instead of solved per twin
by Levinson's recursion, a dense solver's check of both) must give each twin what
:func:`plan_feedforward` gives it alone; the records it keeps (poses only, buffers
reused from chunk to chunk) must be the full records' poses bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines import LoopBatch, make_controller
from baselines.plan import plan_feedforward, plan_feedforwards, run_planned, run_planned_batch
from ztt_env import RandomizationSpec, StageParams
from ztt_env.calibration import calibrated_reference
from ztt_env.loop.accumulators import accumulated_metrics
from ztt_env.plant.api import resolve_seeds

SPEC = RandomizationSpec(omega_rel=0.1, zeta_rel=0.2, gain_rel=0.1, bouc_wen_rel=0.2)


@pytest.fixture(scope="module")
def setting():
    ref = calibrated_reference("spiral", speed=50.0)
    ctrl = make_controller("smc_ndo")
    twins = [StageParams()] + [StageParams().randomize(s, SPEC) for s in (1, 2)]
    return ref, ctrl, twins


def _same_plan(got, alone) -> None:
    assert got.chosen == alone.chosen
    # two solvers of one positive definite system agree to ~1e-12; the learning trials
    # carry that to the RMSE of the last trial, three decades below trial 0
    np.testing.assert_allclose(got.rmse_true, alone.rmse_true, rtol=1e-7)
    scale = np.abs(alone.offset).max()
    np.testing.assert_allclose(got.offset, alone.offset, rtol=0, atol=1e-9 * scale)
    assert got.filter.bound == pytest.approx(alone.filter.bound, rel=1e-9)


def test_each_twin_of_a_batch_gets_the_plan_it_learns_alone(setting, monkeypatch):
    import baselines.ilc.identification as ident
    import baselines.plan as plan

    ref, ctrl, twins = setting
    together = plan_feedforwards(ref, ctrl, twins)  # 3 twins: 10 columns, Cholesky
    alone = [plan_feedforward(ref, ctrl, t) for t in twins]  # 4 columns: Levinson
    for got, one in zip(together, alone, strict=True):
        _same_plan(got, one)
    # in groups of one, with the unpaired identification (one run per channel, against
    # the mean unperturbed run), each twin still learns what it learns alone
    n = ref.n_steps
    monkeypatch.setattr(ident, "_BATCH_VALUES", 2 * 3 * 6 * n)  # 1 plant per group
    monkeypatch.setattr(plan, "_BATCH_VALUES", plan._VALUES_PER_SAMPLE * n)
    unpaired = plan.PLAN_DESIGN.replace(paired=False, trials=2)
    grouped = plan_feedforwards(ref, ctrl, twins, unpaired)
    for got, t in zip(grouped, twins, strict=True):
        _same_plan(got, plan_feedforward(ref, ctrl, t, unpaired))


def test_plans_played_in_one_batch_are_the_runs_played_one_by_one(setting):
    ref, ctrl, twins = setting
    plans = plan_feedforwards(ref, ctrl, twins[:2])
    plants = [twins[0], twins[1], twins[0].replace(sensor_noise=False, quantization=False)]
    seeds = [3, 4, 5]
    use = [plans[0], plans[1], plans[0]]
    res = run_planned_batch(ref, ctrl, plants, seeds, use)
    for i, (p, s, pl) in enumerate(zip(plants, seeds, use, strict=True)):
        one = run_planned(ref, ctrl, p, pl.offset, pl.effort, seed=s)
        np.testing.assert_allclose(res.rmse_true[i], one.metrics.rmse_true, rtol=1e-12)
        np.testing.assert_allclose(res.rmse_measured[i], one.metrics.rmse_measured,
                                   rtol=1e-12)
        assert res.saturation_count[i] == one.metrics.saturation_count
        assert res.probe_out_count[i] == one.metrics.probe_out_count
        assert bool(res.diverged[i]) == bool(one.diverged)


@pytest.mark.parametrize("chunks", [(1000, 1000, 1000, 400), (3, 3, 3, 2, 3)],
                         ids=["serial", "phased"])
def test_pose_records_and_reused_buffers_are_the_full_records_poses(chunks):
    ref = calibrated_reference("logo", speed=50.0)
    ctrl = make_controller("smc_ndo")
    n = 3
    plants = [StageParams(), StageParams().randomize(1, SPEC), StageParams()]
    # run 2 tracks a reference 0.1 mm away: it diverges at once, and its rows of a reused
    # record must be zeros as in a fresh one
    refs = [np.stack([x, x + (1e-4 if x is ref.pos else 0.0)]) for x in
            (ref.pos, ref.vel, ref.acc)]
    ref_idx = np.array([0, 0, 1], dtype=np.int64)
    out: dict[str, list[np.ndarray]] = {"full": [], "poses": []}
    for mode in ("full", "poses"):
        batch = LoopBatch(plants, [ctrl] * n, resolve_seeds(np.array([3, 4, 5]), n))
        last, k0 = None, 0
        for chunk in chunks:
            k = np.full(n, k0, dtype=np.int64)
            rec = batch.run(*refs, ref_idx, k, chunk, np.zeros((n, 0, 3)),
                            np.zeros(n, dtype=np.int64), 2e-5,
                            record=True if mode == "full" else "poses",
                            into=None if mode == "full" else last)
            assert rec is not None
            out[mode] += [rec["q_true"].copy(), rec["q_meas"].copy()]
            last, k0 = rec, k0 + chunk
        assert set(last) == ({"q_true", "q_meas"} if mode == "poses" else
                             {"q_true", "q_meas", "effort", "volts", "flags", "d_hat"})
        assert accumulated_metrics(batch.acc)["diverged"].tolist() == [False, False, True]
    for a, b in zip(out["full"], out["poses"], strict=True):
        assert np.array_equal(a, b)
    assert not np.any(out["poses"][-1][2])  # the diverged run recorded nothing more


def test_the_scoreboards_estimate_counts_a_plans_runs():
    from baselines.ilc import identification_runs
    from baselines.plan import PLAN_DESIGN
    from ztt.scoreboard import estimates

    assert estimates._PLAN_IDENT_RUNS == identification_runs(PLAN_DESIGN)
    assert estimates._PLAN_TRIALS == PLAN_DESIGN.trials


def test_the_normal_equations_solve_as_a_dense_solver_does():
    from scipy.linalg import solve, toeplitz

    from baselines.ilc.identification import _Normal

    rng = np.random.default_rng(0)
    p = rng.standard_normal(4000)
    ac = np.correlate(p, p, "full")[len(p) - 1:len(p) + 299]
    ac[0] *= 1.001
    want = rng.standard_normal((300, 12))
    rhs = toeplitz(ac) @ want
    for keep in (False, True):
        eq = _Normal(p, ac, keep)
        for k in (3, 12, 3):  # Levinson, Cholesky, then Levinson or the kept factor
            got = eq.solve(rhs[:, :k])
            np.testing.assert_allclose(got, solve(toeplitz(ac), rhs[:, :k]), rtol=1e-8,
                                       atol=1e-10)
            np.testing.assert_allclose(got, want[:, :k], rtol=1e-6, atol=1e-8)
        assert (eq._factor is not None) == keep
