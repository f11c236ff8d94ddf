"""Calibration v2 (docs/model.md §4): what is fitted, what is the paper's, and the benchmark's
acceptance on the shipped calibration."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from baselines import make_controller, simulate_batch
from ztt.cli import main
from ztt.experiments.bench import BenchConfig, noise_seeds, run_bench
from ztt.experiments.calibrate import (
    PROPORTION_FACTOR,
    calibrate_reference,
    shape_proportion,
    spiral_amplitude,
)
from ztt_env import StageParams
from ztt_env.calibration import (
    CALIBRATION_NOISE_SEEDS,
    calibrated_reference,
    default_calibration,
    hysteresis_frequency,
    load_calibration,
)
from ztt_env.paper import AXES, paper_results
from ztt_env.protocol import TEST_NOISE_SEEDS
from ztt_env.references import DEFAULT_AMPLITUDE, EVALUATION_NAMES

PAPER = paper_results()
CAL = default_calibration()


def test_packaged_calibration_matches_the_current_default_plant() -> None:
    digest = hashlib.sha256(json.dumps(StageParams().to_dict(), sort_keys=True).encode())
    assert CAL["plant_sha256"] == digest.hexdigest(), \
        "defaults changed: rerun `ztt calibrate --out ztt_env/data`"
    assert set(CAL["references"]) == set(EVALUATION_NAMES)
    assert CAL["noise_seeds"] == list(CALIBRATION_NOISE_SEEDS)


def test_calibration_noise_seeds_are_not_the_benchmarks() -> None:
    assert not set(CALIBRATION_NOISE_SEEDS) & set(TEST_NOISE_SEEDS)
    assert noise_seeds(0, 5) == list(TEST_NOISE_SEEDS)
    with pytest.raises(ValueError, match="used by the calibration fit"):
        noise_seeds(CALIBRATION_NOISE_SEEDS[0] - 1, 3)


def test_spiral_amplitudes_are_the_papers() -> None:
    """The paper: SMC-NDO max errors of 11 nm, 644 and 650 nrad are 0.045 %, 0.088 % and
    0.148 % of the motion, so the motion spans max error / fraction (read from the JSON)."""
    mx = PAPER["max_tracking_error_smcndo"]
    pct = mx["spiral_error_pct_of_motion"]
    err_si = [mx["spiral"]["Z_nm"] * 1e-9, mx["spiral"]["theta_x_nrad"] * 1e-9,
              mx["spiral"]["theta_y_nrad"] * 1e-9]
    span = [e / (pct[ax] / 100.0) for e, ax in zip(err_si, AXES, strict=True)]
    assert spiral_amplitude() == pytest.approx(np.array(span) / 2, rel=1e-12)
    amp = CAL["references"]["spiral"]["amplitude"]
    assert [amp["Z_um"] * 1e-6, amp["theta_x_urad"] * 1e-6, amp["theta_y_urad"] * 1e-6] == \
        pytest.approx(np.array(span) / 2, rel=1e-9)
    assert CAL["references"]["spiral"]["fitted"] == ["duration_s"]


def test_shape_proportions() -> None:
    """Star: a regular star, 1. Logo: letters one height tall, R M R L each 0.6 wide with
    0.3 gaps (docs/model.md: "about 1/4"), so height / row width = 1 / (4·0.6 + 3·0.3)."""
    assert shape_proportion("star") == 1.0
    assert shape_proportion("logo") == pytest.approx(1.0 / (4 * 0.6 + 3 * 0.3), rel=1e-9)
    assert shape_proportion("spiral") is None
    with pytest.raises(ValueError, match="unknown evaluation reference 'hexagon'"):
        shape_proportion("hexagon")


@pytest.mark.parametrize("name", ["star", "logo"])
def test_packaged_shapes_keep_their_proportion(name: str) -> None:
    amp = CAL["references"][name]["amplitude"]
    ratio = amp["theta_x_urad"] / amp["theta_y_urad"] / shape_proportion(name)
    assert 1 / PROPORTION_FACTOR * (1 - 1e-9) <= ratio <= PROPORTION_FACTOR * (1 + 1e-9)
    for key, a_max in zip(("Z_um", "theta_x_urad", "theta_y_urad"), DEFAULT_AMPLITUDE * 1e6,
                          strict=True):
        assert 0 < amp[key] <= a_max * (1 + 1e-12), (key, amp)  # the probe-range limits


@pytest.mark.parametrize("name", EVALUATION_NAMES)
def test_recorded_pid_residuals_are_what_the_plant_gives(name: str) -> None:
    """The file's residuals are those of a PID run on the calibration's noise seeds, and the
    paper values beside them are Table 3's."""
    entry = CAL["references"][name]
    ref = calibrated_reference(name)
    out = simulate_batch(ref, make_controller("pid"), seeds=list(CALIBRATION_NOISE_SEEDS))
    sim = out.rmse_measured.mean(axis=0) * 1e6
    paper = np.array([PAPER["table3_rmse"][name]["PID"][ax] for ax in AXES])
    assert [entry["pid_rmse_paper"][ax] for ax in AXES] == pytest.approx(paper, rel=1e-12)
    assert [entry["pid_rmse_sim"][ax] for ax in AXES] == pytest.approx(sim, rel=1e-9)
    assert [entry["ratio"][ax] for ax in AXES] == pytest.approx(sim / paper, rel=1e-9)


def test_spiral_duration_and_sine_frequency_are_least_squares_in_log() -> None:
    """One free parameter p with RMSE ∝ p^±1: the least-squares optimum in log(sim/paper)
    has mean log residual 0 (the fit stops within its 1e-3 tolerance)."""
    spiral = np.log(list(CAL["references"]["spiral"]["ratio"].values()))
    hyst = np.log(list(CAL["hysteresis"]["ratio"].values()))
    assert abs(spiral.mean()) < 0.01 and abs(hyst.mean()) < 0.01
    assert hysteresis_frequency() == CAL["hysteresis"]["frequency_hz"]
    assert [CAL["hysteresis"]["pid_pct_paper"][ax] for ax in AXES] == \
        [PAPER["hysteresis_max_pct"]["PID"][ax] for ax in AXES]


def test_calibrate_reference_reproduces_the_packaged_spiral() -> None:
    lines: list[str] = []
    entry = calibrate_reference("spiral", log=lines.append)
    assert entry["duration_s"] == pytest.approx(CAL["references"]["spiral"]["duration_s"],
                                                rel=1e-6)
    assert lines and entry["iterations"] <= len(lines)


def test_calibrate_writes_into_the_output_directory(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    before = json.dumps(CAL, sort_keys=True)
    assert main(["calibrate", "--references", "logo", "--out", str(tmp_path)]) == 0
    written = load_calibration(tmp_path / "calibration.json")
    assert list(written["references"]) == ["logo"]
    assert "calibration.json" in capsys.readouterr().out
    assert json.dumps(load_calibration(None), sort_keys=True) == before  # package untouched
    cfg = BenchConfig(references=["logo"], controllers=["pid"], quick=True,
                      experiments=("tracking",),
                      calibration=str(tmp_path / "calibration.json"))
    d = run_bench(cfg, log=lambda s: None).data
    assert d["calibration"]["id"] == written["calibration_id"]


def test_calibration_file_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_calibration(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format_version": 1, "references": {}}))
    with pytest.raises(ValueError, match="format_version=1.*rerun `ztt calibrate`"):
        load_calibration(bad)
    data = json.loads(json.dumps(CAL))
    data["references"]["star"]["duration_s"] = -1.0
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"duration_s=-1\.0"):
        load_calibration(bad)
    data = json.loads(json.dumps(CAL))
    del data["hysteresis"]
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="hysteresis.frequency_hz=None"):
        load_calibration(bad)
    with pytest.raises(ValueError, match="time_scale"):
        calibrated_reference("star", time_scale=0.0)
    with pytest.raises(ValueError, match="'random' is not in the calibration"):
        calibrated_reference("random")


@pytest.mark.slow
def test_full_bench_meets_the_papers_claims_on_the_shipped_calibration() -> None:
    """The full benchmark (5 noise seeds) on the shipped calibration: every check of the
    acceptance block passes, so a change that breaks the paper comparison fails CI."""
    out = run_bench(BenchConfig(), log=lambda s: None)
    d = out.data
    assert out.complete and d["seeds"] == list(TEST_NOISE_SEEDS)
    checks = d["acceptance"]["checks"]
    expected = {"resonances_within_1pct", "tf_denominators_within_1pct",
                "tf_numerators_within_2pct_of_predicted", "resolution_within_1.5x",
                "spiral_amplitudes_are_the_papers", "shapes_keep_their_proportion",
                "ordering_pid_smc_ndo", "improvement_at_least_60pct",
                "hysteresis_smc_ndo_lowest"}
    assert set(checks) == expected
    failing = {k: v["text"] for k, v in checks.items() if not v["pass"]}
    assert not failing, failing
    # every PID cell is reported with its residual, the other rows as predictions
    rows = d["row_summary"]
    assert {k: rows[k]["cells"] for k in rows} == {"PID": 9, "SMC": 9, "SMC-NDO": 9}
    for per in d["tracking"].values():
        for cell in per.values():
            assert set(cell["ratio_to_paper"]) == set(AXES)
            assert cell["spread"]["rmse_measured"]["sd"]["Z"] >= 0.0


def test_a_boolean_duration_is_not_a_number(tmp_path):
    from ztt_env.calibration import calibration_path, load_calibration

    data = json.loads(calibration_path().read_text())
    name = next(iter(data["references"]))
    data["references"][name]["duration_s"] = True  # JSON true is an int to Python
    bad = tmp_path / "calibration.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"duration_s=True must be a finite number > 0"):
        load_calibration(bad)
