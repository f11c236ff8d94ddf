"""The paper benchmark: sysid physics, calibration, ``ztt bench`` end to end, bad input."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from baselines import make_controller, simulate
from ztt.cli import main
from ztt.experiments.bench import BenchConfig, run_bench, write_outputs
from ztt.experiments.report import text_report
from ztt.experiments.sysid import fit_second_order, run_sysid
from ztt_env import StageParams
from ztt_env.calibration import calibrated_reference, default_calibration
from ztt_env.paper import AXES, paper_results

PAPER = paper_results()
TF = PAPER["system_identification"]["transfer_functions"]


# ------------------------------------------------------------------ sysid
def test_second_order_fit_recovers_an_exact_tf() -> None:
    tf = TF["Z"]
    b0, (_, a1, a0) = tf["num"][0], tf["den"]
    f = np.linspace(1, 250, 500)
    s = 2j * np.pi * f
    h = b0 / (s * s + a1 * s + a0)
    assert fit_second_order(f, h) == pytest.approx((b0, a1, a0), rel=1e-6)


def test_sysid_of_linear_plant_returns_the_paper_tfs() -> None:
    """Noise and 16-bit quantisation on, hysteresis and coupling off: TFs within 1%."""
    res = run_sysid(StageParams(hysteresis=False, cross_coupling=False), seed=0)
    assert res.probe_out_count == 0
    for i, ax in enumerate(AXES):
        sim = [res.tf[ax]["num"][0], *res.tf[ax]["den"][1:]]
        pap = [TF[ax]["num"][0], *TF[ax]["den"][1:]]
        assert sim == pytest.approx(pap, rel=0.01), ax
        assert res.resonance_hz[i] == pytest.approx(np.sqrt(TF[ax]["den"][2]) / (2 * np.pi),
                                                    rel=1e-3)
    # a linear plant's slow full-range cycle has the TFs' DC gain
    assert res.large_signal_ratio == pytest.approx(np.ones(3), abs=0.005)


def _bouc_wen_small_signal_ratio(p: StageParams) -> float:
    """(1 - α)/ρ from the discrete Bouc–Wen law of docs/model.md §2.3, in plain numpy.

    ρ is the span of ``v - v_bias - h`` over a full 0–100 V cycle divided by the
    voltage span (a full cycle keeps the nominal stroke); about ``h = 0`` the law
    has ``dh/dv = α``, so the small-signal stroke per volt is ``d_p (1 - α)/ρ``.
    """
    v = np.concatenate([np.linspace(p.v_bias, p.v_max, 2001), np.linspace(p.v_max, p.v_min, 4001),
                        np.linspace(p.v_min, p.v_max, 4001), np.linspace(p.v_max, p.v_min, 4001)])
    h = np.zeros(v.size)
    for k in range(1, v.size):
        dv = v[k] - v[k - 1]
        h[k] = (h[k - 1] + p.bw_alpha * dv - p.bw_beta * abs(dv) * h[k - 1]
                - p.bw_gamma * dv * abs(h[k - 1]))
    last = slice(v.size - 8001, v.size)
    stroke = v[last] - p.v_bias - h[last]
    rho = (stroke.max() - stroke.min()) / (p.v_max - p.v_min)
    return (1.0 - p.bw_alpha) / rho


def test_sysid_of_full_plant_resonances_and_small_signal_gain() -> None:
    """Full chain: resonances within 1% of the paper's; denominators within 1%;
    numerators at the Bouc–Wen small-signal gain (1 - α)/ρ of the paper's, within 2%
    (the paper's TFs are the large-signal model, docs/model.md §2.3); the slow
    full-range cycle sees about the paper's gain."""
    p = StageParams()
    res = run_sysid(p, seed=0)
    d = res.to_dict()
    assert res.probe_out_count == 0
    predicted = _bouc_wen_small_signal_ratio(p)
    assert res.expected_gain_ratio == pytest.approx(predicted, rel=1e-3)
    for i, ax in enumerate(AXES):
        r = d["resonance_hz"][ax]
        assert r["sim"] == pytest.approx(r["paper"], rel=0.01), ax
        err = d["tf"][ax]["error_pct"]
        assert abs(err["a1"]) < 1.0 and abs(err["a0"]) < 1.0, (ax, err)
        assert d["numerator_ratio"][ax] == pytest.approx(predicted, rel=0.02), ax
        assert abs(d["numerator_vs_predicted_pct"][ax]) < 2.0, ax
        # large signal: the full-cycle ρ keeps the TFs' gain (partial swings of some
        # actuators move it by a few %), far above the small-signal 0.82
        assert 0.95 < res.large_signal_ratio[i] < 1.05, (ax, res.large_signal_ratio)
    # coupling on: off-diagonal responses exist but stay small
    off = res.cross_coupling[~np.eye(3, dtype=bool)]
    assert 0.0 < off.max() < 0.2


# --------------------------------------------------------------- ztt bench
def _csv(path: Path) -> Path:
    t = np.linspace(0.0, 2.0, 201)
    rows = np.column_stack([t, 2.0 * np.sin(np.pi * t), 50.0 * np.sin(np.pi * t),
                            30.0 * (1 - np.cos(np.pi * t))])
    np.savetxt(path, rows, delimiter=",", header="t,Z_um,theta_x_urad,theta_y_urad",
               comments="")
    return path


def test_bench_quick_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    csv = _csv(tmp_path / "wave.csv")
    out = tmp_path / "res"
    code = main(["bench", "--quick", "--references", f"star,logo,spiral,{csv}",
                 "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr()
    assert "Tracking (Table 3)" in printed.out and "[ 1/" in printed.err  # table and progress
    table = [ln for ln in printed.out.splitlines() if not ln.startswith("wrote ")]
    assert max(len(ln) for ln in table) <= 80  # readable in an 80-column terminal
    for name in ("benchmark.json", "benchmark.md", "trajectories.png", "hysteresis.png",
                 "staircase.png", "sysid.png", "errors_star.png", "errors_wave.png"):
        assert (out / name).stat().st_size > 0, name
    d = json.loads((out / "benchmark.json").read_text())
    assert d["quick"] is True and d["complete"] is True and d["seed"] == 0 and d["version"]
    for ref in ("star", "logo", "spiral", "wave"):
        for ctrl in ("PID", "SMC", "SMC-NDO"):
            cell = d["tracking"][ref][ctrl]
            assert set(cell["rmse_measured"]) == set(AXES)
            assert all(v > 0 for v in cell["rmse_true"].values())
            assert set(cell["max_error"]) == set(AXES)
    assert d["tracking"]["wave"]["PID"]["paper_rmse"] is None
    assert d["tracking"]["star"]["PID"]["paper_rmse"] == PAPER["table3_rmse"]["star"]["PID"]
    assert d["improvement_pct"]["star"]["Z"]["paper"] == \
        PAPER["table3_rmse"]["star"]["improvement_pct_smcndo_vs_pid"]["Z"]
    assert set(d["resolution"]["SMC-NDO"]) == set(AXES)
    assert d["hysteresis_pct"]["PID"]["Z"]["paper"] == PAPER["hysteresis_max_pct"]["PID"]["Z"]
    assert d["sysid"]["resonance_hz"]["Z"]["paper"] == \
        PAPER["system_identification"]["resonance_hz"]["Z"]
    assert d["calibration"]["id"] == default_calibration()["calibration_id"]
    assert "rmse" in d["units"]


def test_bench_gains_file_changes_the_pid_row(tmp_path: Path) -> None:
    cfg = BenchConfig(references=["logo"], controllers=["pid"], quick=True,
                      experiments=("tracking",))
    base = run_bench(cfg, log=lambda s: None).data["tracking"]["logo"]["PID"]["rmse_measured"]
    gains = tmp_path / "gains.json"
    gains.write_text(json.dumps({"PID": {"kp": 50.0, "ki": 35e6, "kd": 0.0}}))
    assert main(["bench", "--quick", "--references", "logo", "--controllers", "pid",
                 "--gains", str(gains), "--out", str(tmp_path / "r"), "--no-figures"]) == 0
    tuned = json.loads((tmp_path / "r" / "benchmark.json").read_text())
    new = tuned["tracking"]["logo"]["PID"]["rmse_measured"]
    assert tuned["gains"]["PID"]["ki"] == 35e6
    assert all(new[ax] < base[ax] for ax in ("theta_x", "theta_y"))  # a stiffer integral


def test_bench_interrupt_inside_a_reference_still_writes_figures(tmp_path: Path) -> None:
    seen: list[str] = []

    def log(line: str) -> None:
        if not line.startswith("["):  # the plan line before the runs
            return
        seen.append(line)
        if len(seen) == 4:  # after star PID, SMC, SMC-NDO and logo PID
            raise KeyboardInterrupt

    cfg = BenchConfig(references=["star", "logo"], quick=True, experiments=("tracking",))
    out = run_bench(cfg, log=log)
    assert not out.complete and list(out.data["tracking"]["logo"]) == ["PID"]
    names = {p.name for p in write_outputs(out, tmp_path)}
    assert {"benchmark.json", "trajectories.png", "errors_star.png", "errors_logo.png"} <= names


def test_bench_marks_rows_not_fitted_when_the_plant_differs(tmp_path: Path) -> None:
    plant = tmp_path / "plant.json"
    plant.write_text(json.dumps({"noise_std": 3e-9}))
    cfg = BenchConfig(references=["logo"], quick=True, experiments=("tracking",),
                      params=StageParams(noise_std=3e-9))
    d = run_bench(cfg, log=lambda s: None).data
    assert d["calibration"]["applies"] is False
    assert "no row is fitted: the calibration was fitted on another plant" in text_report(d)
    d0 = run_bench(BenchConfig(references=["logo"], quick=True, experiments=("tracking",)),
                   log=lambda s: None).data
    assert d0["calibration"]["applies"] is True and d0["references"]["logo"]["source"] == \
        "calibrated"


def test_csv_named_like_a_paper_reference_gets_no_paper_values(tmp_path: Path) -> None:
    csv = _csv(tmp_path / "star.csv")
    cfg = BenchConfig(references=[str(csv)], controllers=["pid"], quick=True,
                      experiments=("tracking",))
    d = run_bench(cfg, log=lambda s: None).data
    assert list(d["tracking"]) == ["csv:star"]
    assert d["tracking"]["csv:star"]["PID"]["paper_rmse"] is None
    other = tmp_path / "sub"
    other.mkdir()
    with pytest.raises(ValueError, match="would share the result key 'csv:star'"):
        run_bench(BenchConfig(references=[str(csv), str(_csv(other / "star.csv"))],
                              quick=True), log=lambda s: None)


def test_bench_says_up_front_what_it_runs() -> None:
    lines: list[str] = []
    run_bench(BenchConfig(references=["logo"], controllers=["pid"], quick=True,
                          experiments=("resolution",)), log=lines.append)
    assert lines[0].startswith("ztt bench: 1 run (resolution, quick), about ")
    assert lines[1].startswith("[ 1/1] resolution: staircase, PID")


def test_bench_interrupt_keeps_finished_runs(tmp_path: Path) -> None:
    seen: list[str] = []

    def log(line: str) -> None:
        if not line.startswith("["):  # the plan line before the runs
            return
        seen.append(line)
        if len(seen) == 2:
            raise KeyboardInterrupt

    cfg = BenchConfig(references=["logo"], quick=True, experiments=("resolution", "tracking"))
    out = run_bench(cfg, log=log)
    assert not out.complete and out.data["complete"] is False
    assert list(out.data["resolution"]) == ["PID", "SMC"]
    write_outputs(out, tmp_path, figures=False)
    d = json.loads((tmp_path / "benchmark.json").read_text())
    assert d["complete"] is False and "PID" in d["resolution"]
    assert "INCOMPLETE" in text_report(d)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--references", "hexagon"], "--references: 'hexagon' is not allowed"),
        (["--references", "missing.csv"],
         "--references: reference file 'missing.csv' does not exist"),
        (["--controllers", "pid,lqr"], "--controllers: 'lqr' is not allowed"),
        (["--gains", "no_such_gains.json"],
         "--gains: gains file 'no_such_gains.json' does not exist"),
        (["--plant", "no_such_plant.json"],
         "--plant: plant file 'no_such_plant.json' does not exist"),
    ],
)
def test_bench_bad_input_exits_2_with_a_clear_message(args: list[str], match: str,
                                                      capsys: pytest.CaptureFixture) -> None:
    assert main(["bench", "--quick", *args]) == 2
    assert match in capsys.readouterr().err


def test_bench_rejects_malformed_gains_and_outputs(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"pid": 5}))
    assert main(["bench", "--quick", "--gains", str(gains)]) == 2
    assert "'pid' must map to an object of gains, got 5" in capsys.readouterr().err
    gains.write_text(json.dumps({"pid": {"kp": "fifty"}}))
    assert main(["bench", "--quick", "--gains", str(gains)]) == 2
    assert "pid.kp='fifty' must be a number" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["bench", "--quick", "--out", str(afile)]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err
    assert main(["calibrate", "--references", "", "--out", str(tmp_path / "c.json")]) == 2
    assert "--references: no references given" in capsys.readouterr().err
    assert main(["sysid", "--sweep", "0.1", "--out", str(tmp_path)]) == 2
    assert "--sweep: '0.1' is not allowed; allowed: a finite number in [1, 600] [s]" in (
        capsys.readouterr().err)


def test_bench_rejects_non_positive_gains(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"smc": {"lambda_d": -1.0}}))
    assert main(["bench", "--quick", "--gains", str(gains)]) == 2
    err = capsys.readouterr().err
    assert "lambda_d=-1.0 must be" in err and "> 0" in err


def test_bench_speed_divides_the_path_duration(tmp_path: Path) -> None:
    def run(speed: float) -> dict:
        cfg = BenchConfig(references=["logo"], controllers=["pid"], quick=True, speed=speed,
                          experiments=("tracking",))
        return run_bench(cfg, log=lambda s: None).data

    d1, d5 = run(1.0), run(5.0)
    dt = StageParams().dt

    def path_s(d: dict) -> float:
        info = d["references"]["logo"]
        return info["duration_s"] - info["metric_start"] * dt

    cal = default_calibration()["references"]["logo"]["duration_s"]
    assert path_s(d1) == pytest.approx(cal * 0.1, abs=2 * dt)  # --quick: a tenth
    assert path_s(d5) == pytest.approx(cal * 0.1 / 5, abs=2 * dt)
    assert d5["speed"] == 5.0 and d5["references"]["logo"]["amplitude"] == \
        d1["references"]["logo"]["amplitude"]
    # the same path five times faster: the PID's lag error grows on the in-plane axes
    r1, r5 = (d["tracking"]["logo"]["PID"]["rmse_measured"] for d in (d1, d5))
    assert r5["theta_x"] > r1["theta_x"] and r5["theta_y"] > 2 * r1["theta_y"]
    assert "not judged" in " ".join(d5["acceptance"]["notes"])


def test_bench_seeds_give_the_mean_and_spread_of_independent_runs() -> None:
    cfg = BenchConfig(references=["logo"], controllers=["smc_ndo"], quick=True, seeds=3,
                      experiments=("tracking",))
    d = run_bench(cfg, log=lambda s: None).data
    cell = d["tracking"]["logo"]["SMC-NDO"]
    assert d["seeds"] == cell["seeds"] == [0, 1, 2]
    ref = calibrated_reference("logo", time_scale=0.1)
    runs = np.array([simulate(ref, make_controller("smc_ndo"), seed=s).metrics.rmse_measured
                     for s in (0, 1, 2)]) * 1e6
    assert [cell["rmse_measured"][ax] for ax in AXES] == pytest.approx(runs.mean(0), rel=1e-9)
    sd = cell["spread"]["rmse_measured"]["sd"]
    assert [sd[ax] for ax in AXES] == pytest.approx(runs.std(0, ddof=1), rel=1e-6)
    assert all(v > 0 for v in sd.values())  # SMC-NDO sits at the noise floor


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--seeds", "0"], "--seeds: 0 is not allowed; allowed: an integer >= 1"),
        (["--seed", "900000", "--seeds", "2"], "were used by the calibration fit"),
        (["--speed", "0.5"], r"--speed: '0.5' is not allowed; allowed: a finite number in "
                             r"\[1, 100\]"),
        (["--speed", "5", "--references", "sine"], "--speed: 5 applies to the calibrated"),
    ],
)
def test_bench_rejects_bad_seeds_and_speed(args: list[str], match: str,
                                           capsys: pytest.CaptureFixture) -> None:
    assert main(["bench", "--quick", "--no-figures", *args]) == 2
    assert re.search(match, capsys.readouterr().err)


def test_row_summary_counts_cells_by_fold_factor() -> None:
    from ztt.experiments.acceptance import row_summary

    ratios = {"Z": 1.2, "theta_x": 1 / 1.3, "theta_y": 3.0}  # x1.2, x1.3, x3
    data = {"tracking": {"star": {"PID": {"ratio_to_paper": ratios},
                                  "SMC": {"ratio_to_paper": {ax: 0.5 for ax in AXES}}},
                         "wave": {"PID": {"ratio_to_paper": None}}}}
    rows = row_summary(data)
    assert rows["PID"]["cells"] == 3 and rows["PID"]["within_1.25x"] == 1
    assert rows["PID"]["within_2x"] == 2 and rows["PID"]["ratio_range"] == [1 / 1.3, 3.0]
    assert rows["SMC"]["within_1.25x"] == 0 and rows["SMC"]["within_2x"] == 3  # x2 included


def test_acceptance_checks_can_fail() -> None:
    """Each paper check flips to FAIL when the numbers it judges are made wrong."""
    from ztt.experiments.acceptance import acceptance

    cfg = BenchConfig(quick=True, experiments=("tracking", "hysteresis"))
    base = run_bench(cfg, log=lambda s: None).data
    checks = base["acceptance"]["checks"]
    for name in ("spiral_amplitudes_are_the_papers", "shapes_keep_their_proportion",
                 "ordering_pid_smc_ndo", "hysteresis_smc_ndo_lowest"):
        assert checks[name]["pass"], (name, checks[name])
    # (a quick run's short logo may miss the 60 % improvement on Z; only the change counts)
    before = {k for k, v in checks.items() if not v["pass"]}

    def failing(edit) -> set[str]:
        d = json.loads(json.dumps(base))
        edit(d)
        return {k for k, v in acceptance(d)["checks"].items() if not v["pass"]} - before

    def squash_star(d: dict) -> None:  # a star 4 times wider in θx than a regular one
        d["references"]["star"]["amplitude"]["theta_y"] = \
            d["references"]["star"]["amplitude"]["theta_x"] / 4

    def move_spiral(d: dict) -> None:
        d["references"]["spiral"]["amplitude"]["Z"] *= 0.98

    def swap_star_z(d: dict) -> None:
        cells = d["tracking"]["star"]
        cells["PID"]["rmse_measured"]["Z"], cells["SMC-NDO"]["rmse_measured"]["Z"] = \
            cells["SMC-NDO"]["rmse_measured"]["Z"], cells["PID"]["rmse_measured"]["Z"]
        d["improvement_pct"]["star"]["Z"]["sim"] = 10.0

    def ndo_hysteresis_up(d: dict) -> None:
        d["hysteresis_pct"]["SMC-NDO"]["theta_x"]["sim"] = 10.0

    assert failing(squash_star) == {"shapes_keep_their_proportion"}
    assert failing(move_spiral) == {"spiral_amplitudes_are_the_papers"}
    assert failing(swap_star_z) == {"ordering_pid_smc_ndo", "improvement_at_least_60pct"} - before
    assert failing(ndo_hysteresis_up) == {"hysteresis_smc_ndo_lowest"}

    def improvement(d: dict, star_z: float) -> bool:
        for per in d["improvement_pct"].values():
            for cell in per.values():
                cell["sim"] = 90.0
        d["improvement_pct"]["star"]["Z"]["sim"] = star_z
        return acceptance(d)["checks"]["improvement_at_least_60pct"]["pass"]

    assert improvement(json.loads(json.dumps(base)), 60.0)
    assert not improvement(json.loads(json.dumps(base)), 59.9)
