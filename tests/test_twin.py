"""The twin: experiment design, record files, the linear start and the grey-box fit.

Independent checks: the discrete mode against ``scipy.signal``; the gain/coupling
solve against the forward formula in numpy; the FRF of a simulated linear plant against
``scipy.signal`` of its own parameters; the round trip against the plants it was given;
the standard errors against the spread over noise seeds (slow).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from ztt.cli import main
from ztt_env import RandomizationSpec, StageParams
from ztt_env.plant import simulate_open_loop, small_signal_stroke_per_volt
from ztt_env.twin.design import design_experiment, segments
from ztt_env.twin.fit import simulate_record
from ztt_env.twin.identify import identify
from ztt_env.twin.linear import fit_linear, frf, gains_and_coupling, mode_response
from ztt_env.twin.records import (
    Record,
    effort_to_volts,
    read_record,
    volts_to_effort,
    write_record,
)

WIDE = RandomizationSpec(omega_rel=0.2, zeta_rel=0.3, gain_rel=0.2, bouc_wen_rel=0.3,
                         coupling_abs=0.08, noise_scale=(0.5, 2.0))
SHORT = 15.0  # [s]: the shortest experiment, for fast round trips


def _run(plant: StageParams, duration: float = SHORT, seed: int = 3) -> Record:
    exp = design_experiment(duration)
    res = simulate_open_loop(volts_to_effort(exp.volts, plant), plant, seed=seed)
    return Record(t=exp.t, volts=exp.volts, pose=res.q_meas[0])


def test_the_design_starts_and_ends_at_the_bias_inside_every_range():
    p = StageParams()
    exp = design_experiment()
    assert exp.t[-1] + exp.dt == pytest.approx(30.0)
    np.testing.assert_array_equal(exp.volts[0], p.v_bias)
    np.testing.assert_allclose(exp.volts[-1], p.v_bias, atol=1e-9)
    assert exp.volts.min() > p.v_min and exp.volts.max() < p.v_max
    assert segments(len(exp.t), exp.dt) == exp.bounds  # found again from the length alone
    b = exp.bounds
    assert [b[k] for k in b] == sorted(b.values()) and b["end"][1] == len(exp.t)
    np.testing.assert_array_equal(exp.volts[slice(*b["rest"])], p.v_bias)
    # a stage whose gains are 30 % above the paper's keeps every probe in range
    strong = p.replace(dc_gain=tuple(1.3 * g for g in p.dc_gain))
    res = simulate_open_loop(volts_to_effort(exp.volts, strong), strong, seed=0)
    assert not res.probe_out.any() and not res.saturated.any()


def test_the_residual_tests_keep_their_false_alarm_rate_on_white_noise():
    # white residuals, independent of a coloured input: each test's risk is RISK (1 %),
    # with Bonferroni over lags and channels at most that; 400 draws give at most
    # 4 expected alarms, and 15 is 5 sigma above (binomial sd 2)
    from ztt_env.twin.checks import RISK, cross_correlation, whiteness

    rng = np.random.default_rng(0)
    u = np.cumsum(rng.normal(size=(20_000, 3)), axis=0)  # a random walk: strongly coloured
    white = sum(not whiteness(rng.normal(size=(20_000, 3))).passed for _ in range(200))
    xcorr = sum(not cross_correlation(rng.normal(size=(20_000, 3)), u).passed
                for _ in range(200))
    assert white + xcorr <= 15 and RISK == 0.01
    # and a coloured residual fails at once
    e = rng.normal(size=(20_000, 3))
    assert not whiteness(e + np.roll(e, 1, axis=0)).passed


def test_the_multisine_puts_each_actuator_on_its_own_lines():
    exp = design_experiment(SHORT, seed=4)
    a, b = exp.bounds["multisine"]
    per = 10000
    one = exp.volts[a + per:a + 2 * per] - 50.0
    spec = np.abs(np.fft.rfft(one, axis=0))
    for act in range(3):
        lines = np.flatnonzero(spec[:, act] > 1e-6 * spec[:, act].max())
        assert lines.size > 100 and np.all(lines % 3 == act)


def test_the_mode_is_scipys_zoh_discretisation():
    w, z, dt = 2 * np.pi * 150.0, 0.03, 1e-4
    num, den, _ = signal.cont2discrete(([w * w], [1.0, 2 * z * w, w * w]), dt, "zoh")
    f = np.linspace(1.0, 2000.0, 300)
    _, h = signal.freqz(np.ravel(num), den, worN=f, fs=1.0 / dt)
    np.testing.assert_allclose(mode_response(f, w, z, dt), h, rtol=1e-9)


def test_gains_and_coupling_invert_the_small_signal_map():
    p = StageParams()
    c = np.array([[0.0, 0.05, -0.02], [0.07, 0.0, 0.01], [-0.04, 0.03, 0.0]])
    g = np.array([0.9, 1.15, 1.05])
    j = np.asarray(p.jinv)
    k = small_signal_stroke_per_volt(p) * np.linalg.inv(j) @ (np.eye(3) + c) @ j @ np.diag(
        g) @ np.linalg.inv(j)
    g0, c_out = gains_and_coupling(k, p)
    np.testing.assert_allclose(g0, g * np.asarray(p.dc_gain), rtol=1e-12)
    np.testing.assert_allclose(c_out, c, atol=1e-12)


def test_the_frf_of_a_linear_plant_is_scipys_of_its_own_parameters():
    # no hysteresis, no noise: the averaged multisine FRF is exact at its lines
    p = StageParams().randomize(11, WIDE).replace(hysteresis=False, sensor_noise=False,
                                                  quantization=False)
    exp = design_experiment(SHORT)
    q = simulate_record(p, exp.volts)[0]
    resp = frf(exp.volts, q, exp.bounds["multisine"], exp.dt)
    # the static map from volts to the quasi-static pose, in numpy
    j = np.asarray(p.jinv)
    g = np.asarray(p.dc_gain) / np.asarray(StageParams().dc_gain)
    k = p.stroke_per_volt * np.linalg.inv(j) @ (np.eye(3) + np.asarray(p.coupling)) @ j \
        @ np.diag(g) @ np.linalg.inv(j)
    for i in range(3):
        w, z = p.omega[i], p.zeta[i]
        num, den, _ = signal.cont2discrete(([w * w], [1.0, 2 * z * w, w * w]), p.dt, "zoh")
        for a in range(3):
            _, h = signal.freqz(np.ravel(num), den, worN=resp.f[a], fs=1.0 / p.dt)
            np.testing.assert_allclose(resp.h[i, a], k[i, a] * h, rtol=1e-6,
                                       atol=1e-9 * np.abs(k[i]).max())
    lin = fit_linear(resp, p.dt)
    np.testing.assert_allclose(lin.omega, p.omega, rtol=1e-7)
    np.testing.assert_allclose(lin.zeta, p.zeta, rtol=1e-6)
    np.testing.assert_allclose(lin.gain, k, rtol=1e-6, atol=1e-9 * np.abs(k).max())


def test_a_record_round_trips_through_its_csv(tmp_path):
    exp = design_experiment(SHORT)
    rec = _run(StageParams())
    rec.true_pose = rec.pose + 1e-9
    path = write_record(tmp_path / "run.csv", rec)
    back = read_record(path, need=("volts", "pose"))
    np.testing.assert_allclose(back.t, exp.t, atol=5e-8)
    np.testing.assert_allclose(back.volts, rec.volts, atol=5e-7)
    np.testing.assert_allclose(back.pose, rec.pose, atol=5e-13)
    np.testing.assert_allclose(back.true_pose, rec.true_pose, atol=5e-13)
    u = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(volts_to_effort(effort_to_volts(u, StageParams()),
                                               StageParams()), u, rtol=1e-9)


@pytest.mark.parametrize("seed", [5001, 5007])
def test_identify_recovers_a_known_plant(seed):
    plant = StageParams().randomize(seed, WIDE)
    idf = identify(_run(plant))
    tw = idf.twin
    assert not idf.warnings, idf.warnings
    np.testing.assert_allclose(tw.omega, plant.omega, rtol=1e-3)
    np.testing.assert_allclose(tw.zeta, plant.zeta, rtol=0.03)
    np.testing.assert_allclose(tw.dc_gain, plant.dc_gain, rtol=0.01)
    np.testing.assert_allclose(tw.coupling, plant.coupling, atol=0.003)
    assert tw.noise_std == pytest.approx(plant.noise_std, rel=0.1)
    for k in ("bw_alpha", "bw_beta", "bw_gamma"):
        assert getattr(tw, k) == pytest.approx(getattr(plant, k), rel=0.1)
    for part in ("fitting", "validation"):
        assert min(idf.fit_pct[part].values()) > 99.0
    assert idf.white.passed and idf.xcorr.passed


def test_a_plant_outside_the_family_is_flagged():
    plant = StageParams().randomize(5003, WIDE)
    lag = identify(_run(plant.replace(amplifier_lag=True, amp_lag_hz=300.0)))
    assert lag.warnings and not lag.white.passed
    flat = identify(_run(plant.replace(hysteresis=False)))
    assert flat.twin.bw_alpha < 1e-3
    assert any(w.startswith("no hysteresis found") for w in flat.warnings), flat.warnings


def test_the_cli_round_trip_writes_a_twin_every_plant_command_reads(tmp_path, capsys):
    plant = StageParams().randomize(5002, WIDE)
    (tmp_path / "plant.json").write_text(json.dumps(plant.to_dict()))
    d, r, out = tmp_path / "d.csv", tmp_path / "r.csv", tmp_path / "tw"
    assert main(["identify", "--design", str(d), "--duration", str(SHORT)]) == 0
    assert main(["simulate", "--plant", str(tmp_path / "plant.json"), "--voltages", str(d),
                 "--out", str(r), "--seed", "2", "--true-pose"]) == 0
    side = json.loads(r.with_suffix(".json").read_text())
    assert side["saturation_count"] == 0 and side["probe_out_count"] == 0
    assert "true_Z_um" in r.read_text().splitlines()[0]
    assert main(["identify", str(r), "--out", str(out)]) == 0
    doc = json.loads((out / "identify.json").read_text())
    assert set(doc["parameters"]) >= {"omega_Z", "bw_alpha", "noise_std", "coupling_12"}
    assert all(np.isfinite(v["se"]) and v["se"] >= 0 for v in doc["parameters"].values())
    for name in ("identify.md", "frf.png", "hysteresis.png", "validation.png"):
        assert (out / name).is_file()
    twin = StageParams.from_file(out / "twin.json")
    assert twin.omega == pytest.approx(plant.omega, rel=1e-3)
    # the twin is a --plant file of the closed-loop simulator and of the env
    run = tmp_path / "cl.csv"
    assert main(["simulate", "--plant", str(out / "twin.json"), "--reference", "spiral",
                 "--speed", "20", "--controller", "smc_ndo", "--gains", "default",
                 "--out", str(run)]) == 0
    m = json.loads(run.with_suffix(".json").read_text())
    assert set(m["metrics"]["rmse_true"]) == {"Z", "theta_x", "theta_y"}
    import gymnasium as gym

    env = gym.make("ztt_env:ZTTStage-v2", plant_params=str(out / "twin.json"))
    env.reset(seed=0)
    assert env.unwrapped.config.plant_params == twin
    capsys.readouterr()


def _bad(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


def _rows(n: int, dt: float = 1e-4, v: float = 50.0) -> list[str]:
    return [f"{k * dt:.7f},{v},{v},{v},0,0,0" for k in range(n)]


HEAD = "t,v1,v2,v3,Z_um,theta_x_urad,theta_y_urad"


@pytest.mark.parametrize(("text", "match"), [
    ("t,v1,v2,Z_um,theta_x_urad,theta_y_urad\n0,50,50,0,0,0\n", "missing column 'v3'"),
    (HEAD + ",extra\n", "unknown column 'extra'"),
    ("\n".join([HEAD, *_rows(200)[:50], "0.0050000,50,50,50,0,0,nan", *_rows(200)[51:]]),
     "row 52, column theta_y_urad"),
    ("\n".join([HEAD, *_rows(200)[:60], "0.0060000,50,50,abc,0,0,0", *_rows(200)[61:]]),
     "row 62, column v3: 'abc' is not a number"),
    ("\n".join([HEAD, *_rows(200, dt=2e-4)]), "allowed: a uniform step of 0.0001 s"),
    ("\n".join([HEAD, *_rows(50)]), "needs at least 100"),
    ("\n".join([HEAD, *_rows(200)[:10], "0.0010000,50,120,50,0,0,0", *_rows(200)[11:]]),
     "row 12, column v2: 120 V is outside the amplifier range"),
    ("\n".join([HEAD, *_rows(200)[:10], "0.0010000,50,50,50,40,0,0", *_rows(200)[11:]]),
     "outside its range"),
    ("\n".join([HEAD, *_rows(200)[:10], "0.0010000,50,50,50", *_rows(200)[11:]]),
     "row 12: 4 cells; expected 7"),
    ("\n".join([HEAD, *_rows(200)[:20], "", *_rows(200)[20:]]), "row 22: an empty or comment"),
    ("\n".join([HEAD, *_rows(200)]), "outside the experiment's length; allowed: 15 to 600 s"),
])
def test_a_bad_run_is_one_line_naming_file_row_and_column(tmp_path, capsys, text, match):
    p = _bad(tmp_path, text)
    out = tmp_path / "out"
    assert main(["identify", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ztt: error:") and match in err and str(p) in err, err
    assert "\n" not in err and not out.exists()


@pytest.mark.parametrize(("args", "flag"), [
    (["identify", "RUN", "--duration", "20"], "--duration"),
    (["identify", "RUN", "--seed", "3"], "--seed"),
    (["identify", "--design", "D", "--out", "O"], "--out"),
    (["simulate", "--voltages", "D", "--speed", "5"], "--speed")])
def test_a_flag_the_mode_does_not_use_is_refused(tmp_path, capsys, args, flag):
    files = {"RUN": str(tmp_path / "r.csv"), "D": str(tmp_path / "d.csv"),
             "O": str(tmp_path / "o")}
    argv = [files.get(a, a) for a in args] + (["--out", str(tmp_path / "x.csv")]
                                              if args[0] == "simulate" else
                                              ["--out", str(tmp_path / "o")]
                                              if "RUN" in args else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("ztt: error: " + flag) and err.count("\n") == 1, err
    assert not list(tmp_path.iterdir())


def test_an_actuator_never_excited_and_bad_files_are_refused(tmp_path, capsys):
    d, r = tmp_path / "d.csv", tmp_path / "r.csv"
    assert main(["identify", "--design", str(d), "--duration", str(SHORT)]) == 0
    rec = read_record(d)
    rec.volts[:, 1] = 50.0
    rec.pose = np.zeros_like(rec.volts)
    write_record(r, rec)
    capsys.readouterr()
    assert main(["identify", str(r), "--out", str(tmp_path / "o")]) == 2
    assert "actuator 2 is never excited" in capsys.readouterr().err
    (tmp_path / "p.json").write_text(json.dumps({"omega": [700.0, 1000.0, 1100.0],
                                                 "bogus": 1}))
    assert main(["simulate", "--plant", str(tmp_path / "p.json"), "--voltages", str(d),
                 "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "--plant" in err and "p.json" in err and "bogus" in err and err.count("\n") == 1
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.slow
def test_standard_errors_match_the_spread_over_noise_seeds():
    # 20 noise seeds of one plant; with residuals independent and of unit variance the
    # least-squares standard error is the spread of the estimate. The sample std of 20
    # draws is within 0.6-1.4 of the true one at about 3 sigma; a factor 2 either way is
    # well outside chance.
    plant = StageParams().randomize(5000, WIDE)
    vals, ses = [], []
    for s in range(20):
        idf = identify(_run(plant, seed=100 + s))
        est = idf.fit.estimates()
        vals.append([v for v, _ in est.values()])
        ses.append([e for _, e in est.values()])
    ratio = np.std(vals, axis=0, ddof=1) / np.mean(ses, axis=0)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), dict(zip(est, np.round(ratio, 2),
                                                           strict=True))


def test_a_plan_in_an_exact_linear_twin_converges_as_the_ilc_theory_says(tmp_path, capsys):
    # the ILC's ideal-plant check (tests/test_ilc.py), through `ztt plan`: on the linear
    # noise-free plant the error contracts every trial and ends below 1 % of the base's
    ideal = tmp_path / "ideal.json"
    ideal.write_text(json.dumps(StageParams.ideal().to_dict()))
    out = tmp_path / "plan"
    assert main(["plan", "--plant", str(ideal), "--reference", "logo", "--speed", "20",
                 "--controller", "smc_ndo", "--out", str(out), "--no-figures"]) == 0
    doc = json.loads((out / "plan.json").read_text())
    rmse = np.array([[r[a] for a in ("Z", "theta_x", "theta_y")]
                     for r in doc["predicted_rmse_true"]])
    assert np.all(rmse[1:] < rmse[:-1]) and np.all(rmse[-1] < 0.01 * rmse[0])
    assert doc["chosen_trial"] == len(rmse) - 1 and doc["convergence_bound"] < 0.55
    # played on that plant, the plan does what the twin predicted
    run = tmp_path / "run.csv"
    assert main(["simulate", "--plant", str(ideal), "--reference", "logo", "--speed", "20",
                 "--controller", "smc_ndo", "--feedforward", str(out / "feedforward.csv"),
                 "--out", str(run)]) == 0
    got = json.loads(run.with_suffix(".json").read_text())["metrics"]["rmse_true"]
    np.testing.assert_allclose([got[a] for a in ("Z", "theta_x", "theta_y")], rmse[-1],
                               rtol=1e-6)
    # a feed-forward of another reference or speed is refused in one line
    capsys.readouterr()
    for args in (["--reference", "logo", "--speed", "50"], ["--reference", "star",
                                                             "--speed", "20"]):
        assert main(["simulate", "--plant", str(ideal), *args, "--controller", "smc_ndo",
                     "--feedforward", str(out / "feedforward.csv"),
                     "--out", str(tmp_path / "x.csv")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("ztt: error: --feedforward:") and err.count("\n") == 1
    assert not (tmp_path / "x.csv").exists()


def test_a_zero_feedforward_reproduces_the_base_bit_for_bit(tmp_path):
    from baselines import make_controller, simulate
    from baselines.plan import Plan, read_feedforward, run_planned, write_feedforward
    from ztt_env.calibration import calibrated_reference

    ref = calibrated_reference("spiral", speed=50)
    ctrl = make_controller("smc_ndo")
    zero = np.zeros_like(ref.pos)
    plan = Plan(reference=ref, offset=zero, effort=zero, rmse_true=np.zeros((1, 3)), chosen=0,
                design=None, filter=None)
    off, eff = read_feedforward(write_feedforward(tmp_path / "ff.csv", plan), ref)
    a = run_planned(ref, ctrl, StageParams(), off, eff, seed=3)
    b = simulate(ref, ctrl, StageParams(), seed=3)
    for name in ("q_true", "q_meas", "effort", "volts", "flags"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_a_twin_entry_cell_is_the_same_steps_run_by_hand(tmp_path, monkeypatch):
    from baselines import make_controller
    from baselines.gains_file import read_gains_file
    from baselines.plan import plan_feedforward, run_planned
    from ztt.scoreboard import ScoreboardConfig, run_scoreboard, twin_entry
    from ztt_env.calibration import calibrated_reference
    from ztt_env.protocol import TEST_NOISE_SEEDS, TWIN_EXPERIMENT_SEED

    assert TWIN_EXPERIMENT_SEED not in TEST_NOISE_SEEDS
    monkeypatch.setenv("ZTT_TWIN_CACHE", str(tmp_path / "twins"))
    entry = twin_entry(quick=True, speeds=(50.0,))
    cfg = ScoreboardConfig(entries=[entry], references=["spiral"], speeds=[50.0],
                           nominal_only=True, noise_seeds=[3])
    data = run_scoreboard(cfg, progress=False, log=lambda _m: None)
    cell = next(c for c in data["cells"] if c["entry"] == entry.name)
    # by hand: the experiment on the plant with the entry's noise seed, the fit (template:
    # the paper's stage), the plan in the twin, the plan on the plant with the test seed
    plant = StageParams()
    exp = design_experiment(SHORT)
    res = simulate_open_loop(volts_to_effort(exp.volts, plant), plant, seed=TWIN_EXPERIMENT_SEED)
    twin = identify(Record(t=exp.t, volts=exp.volts, pose=res.q_meas[0])).twin
    name, gains = read_gains_file("default")
    ctrl = make_controller(name, gains=gains)
    ref = calibrated_reference("spiral", speed=50.0)
    plan = plan_feedforward(ref, ctrl, twin)
    run = run_planned(ref, ctrl, plant, plan.offset, plan.effort, seed=3)
    got = [cell["rmse_true"][a] * 1e-6 for a in ("Z", "theta_x", "theta_y")]  # µm, µrad
    np.testing.assert_allclose(got, run.metrics.rmse_true, rtol=1e-9)
    assert len(list((tmp_path / "twins").glob("*.json"))) == 1  # the noise-free run reuses it


def test_a_cold_run_says_up_front_how_many_twins_it_fits(tmp_path, monkeypatch):
    from ztt.scoreboard import ScoreboardConfig, twin_entry
    from ztt.scoreboard.estimates import plan_text

    monkeypatch.setenv("ZTT_TWIN_CACHE", str(tmp_path / "twins"))
    cfg = ScoreboardConfig(entries=[twin_entry(quick=True, speeds=(50.0,))],
                           references=["spiral"], speeds=[50.0], nominal_only=True,
                           noise_seeds=[3])
    assert "first the twin entries fit 1 twin " in plan_text(cfg)  # the noise-free copy shares
    (tmp_path / "twins").mkdir()
    from ztt.scoreboard.twin_entry import _twin_path
    from ztt_env.protocol import TWIN_EXPERIMENT_SEED
    from ztt_env.twin.design import DURATION_RANGE_S
    _twin_path(StageParams(), DURATION_RANGE_S[0], TWIN_EXPERIMENT_SEED).write_text("{}")
    assert "first the twin entries fit" not in plan_text(cfg)  # warm: no fit line
