"""Tests of ``ztt scoreboard`` (ztt/scoreboard/) and its aliases.

Short references (``--quick``: the calibrated shapes shortened by
``quick_time_scale``) keep every run small.
"""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import ztt.scoreboard as sb
import ztt.scoreboard.runs as sb_runs
import ztt.scoreboard_command as sb_cli
from baselines import make_controller, simulate
from baselines.smc_ndo import SMCNDOGains
from ztt.cli import main
from ztt_env import StageParams
from ztt_env.calibration import calibrated_reference
from ztt_env.paper import AXES
from ztt_env.protocol import (
    ILC_TRAINING_SEED_BASE,
    TEST_PLANT_SEEDS,
    ilc_training_seeds,
    test_plants,
)

CELL_KEYS = {"entry", "reference", "speed", "plants", "rmse_true", "rmse_true_worst",
             "rmse_measured", "rmse_true_noise_free", "ratio", "saturated", "probe_out",
             "diverged"}


def _quiet(_line: str) -> None:
    pass


def _cell(data: dict, entry: str, plants: str, reference: str = "logo") -> dict:
    (c,) = [c for c in data["cells"] if c["entry"] == entry and c["plants"] == plants
            and c["reference"] == reference]
    return c


@pytest.fixture(scope="module")
def small_run() -> dict:
    """smc and smc_ndo on logo x20 (quick), nominal seeds 0 and 1, 2 test plants."""
    cfg = sb.ScoreboardConfig(entries=[sb.baseline_entry("smc"), sb.baseline_entry("smc_ndo")],
                              references=["logo"], speeds=[20.0], quick=True, noise_seeds=[0, 1])
    return sb.run_scoreboard(cfg, log=_quiet, progress=False)


def _direct(ctrl: str, plant: StageParams, seed: int) -> tuple[np.ndarray, int]:
    """``baselines.simulate`` on the scoreboard's reference: (true, measured) RMSE (2, 3) in
    µm / µrad, and the saturated samples."""
    ref = calibrated_reference("logo", speed=20.0, time_scale=sb.quick_time_scale(20.0))
    m = simulate(ref, make_controller(ctrl), plant, seed=seed).metrics
    return np.array([m.rmse_true, m.rmse_measured]) * 1e6, m.saturation_count


def test_a_cell_is_the_mean_of_the_runs_of_baselines_simulate(small_run: dict) -> None:
    nominal = StageParams()
    runs = [_direct("smc", nominal, s)[0] for s in (0, 1)]
    c = _cell(small_run, "smc", "nominal")
    assert c["n_runs"] == 2 and c["rmse_true_worst"] is None
    for j, a in enumerate(AXES):
        assert c["rmse_true"][a] == pytest.approx(np.mean([r[0, j] for r in runs]), rel=1e-12)
        assert c["rmse_measured"][a] == pytest.approx(np.mean([r[1, j] for r in runs]),
                                                      rel=1e-12)
    quiet = nominal.replace(sensor_noise=False, quantization=False)
    nf = _direct("smc", quiet, 0)[0]
    assert [c["rmse_true_noise_free"][a] for a in AXES] == pytest.approx(nf[0], rel=1e-12)
    # the test plants: seeds 1000, 1001, noise seed 0; mean and worst
    plants = test_plants(seeds=TEST_PLANT_SEEDS[:2])
    runs = [_direct("smc", p, 0) for p in plants]
    c = _cell(small_run, "smc", "test")
    for j, a in enumerate(AXES):
        vals = [r[0][0, j] for r in runs]
        assert c["rmse_true"][a] == pytest.approx(np.mean(vals), rel=1e-12)
        assert c["rmse_true_worst"][a] == pytest.approx(max(vals), rel=1e-12)
    assert c["saturated"] == sum(int(r[1]) for r in runs)


def test_the_ratio_is_the_mean_of_the_per_run_ratios(small_run: dict) -> None:
    plants = test_plants(seeds=TEST_PLANT_SEEDS[:2])
    smc = np.array([_direct("smc", p, 0)[0][0] for p in plants])       # (2 plants, 3 axes)
    ndo = np.array([_direct("smc_ndo", p, 0)[0][0] for p in plants])
    by_hand = (smc / ndo).mean(axis=0)
    c = _cell(small_run, "smc", "test")
    assert [c["ratio"][a] for a in AXES] == pytest.approx(by_hand, rel=1e-12)
    assert c["ratio_mean"] == pytest.approx(by_hand.mean(), rel=1e-12)
    assert all(v == 1.0 for v in _cell(small_run, "smc_ndo", "test")["ratio"].values())
    (score,) = [s for s in small_run["scores"] if s["entry"] == "smc" and s["plants"] == "test"]
    assert score["score"] == pytest.approx(by_hand.mean(), rel=1e-12)  # one reference


def _gains_file(tmp_path: Path) -> Path:
    p = tmp_path / "gains.json"
    p.write_text(json.dumps({"gains": {"smc_ndo": SMCNDOGains.paper().to_dict()}}))
    return p


def _csv(tmp_path: Path, columns: int = 4) -> Path:
    t = np.linspace(0.0, 0.3, 31)
    s = np.sin(np.pi * t / 0.3) ** 2
    rows = np.column_stack([t, 2.0 * s, 40.0 * s, -30.0 * s])[:, :columns]
    p = tmp_path / ("user.csv" if columns == 4 else "bad.csv")
    p.write_text("\n".join(",".join(f"{x:.6g}" for x in r) for r in rows) + "\n")
    return p


def test_quick_writes_the_three_files_with_the_schema(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sb"
    csv = _csv(tmp_path)
    assert main(["scoreboard", "--quick", "--entries", "pid,smc_ndo,tuned", "--gains",
                 str(_gains_file(tmp_path)), "--references", f"logo,{csv}", "--speeds", "5,50",
                 "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr()
    assert "QUICK RUN" in printed.out and "estimated time" in printed.err
    assert {p.name for p in out.iterdir()} == {"scoreboard.json", "scoreboard.md",
                                               "scoreboard.png"}
    data = json.loads((out / "scoreboard.json").read_text())
    assert {"cells", "entries", "scores", "protocol", "timings", "complete"} <= set(data)
    assert data["complete"] is True and data["protocol"]["comparable"] is False
    assert {"noise_seeds", "test_plant_seeds", "speeds", "calibration_id"} <= set(
        data["protocol"])
    assert data["protocol"]["noise_seeds"] == [0]
    assert data["protocol"]["test_plant_seeds"] == list(TEST_PLANT_SEEDS[:2])
    kinds = {e["name"]: e["kind"] for e in data["entries"]}
    assert kinds == {"pid": "baseline", "smc_ndo": "baseline", "tuned-smc_ndo": "tuned"}
    tuned = next(e for e in data["entries"] if e["kind"] == "tuned")
    assert tuned["controller"] == "smc_ndo" and tuned["gains_file"].endswith("gains.json")
    # 3 entries x (logo at 2 speeds + the CSV once) x 2 plant sets
    assert len(data["cells"]) == 3 * 3 * 2
    for c in data["cells"]:
        assert CELL_KEYS <= set(c)
        for k in ("rmse_true", "rmse_measured", "rmse_true_noise_free", "ratio"):
            assert set(c[k]) == set(AXES)
        assert (c["rmse_true_worst"] is None) == (c["plants"] == "nominal")
        if c["entry"] == "tuned-smc_ndo":  # the paper's gains from a file: the same runs
            assert all(v == 1.0 for v in c["ratio"].values())
    assert {c["speed"] for c in data["cells"] if c["reference"] == "user"} == {1.0}
    assert {(s["entry"], s["speed"], s["plants"]) for s in data["scores"]} == {
        (e, k, p) for e in kinds for k in (1.0, 5.0, 50.0) for p in ("nominal", "test")}
    md = (out / "scoreboard.md").read_text()
    assert "QUICK RUN" in md and "tuned-smc_ndo" in md


def test_compare_and_eval_are_scoreboard_aliases(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    gains = _gains_file(tmp_path)
    assert main(["compare", "--gains", str(gains), "--quick", "--references", "logo",
                 "--speeds", "50", "--nominal-only", "--no-figures", "--no-progress"]) == 0
    data = json.loads((tmp_path / "scoreboard.json").read_text())  # beside the gains file
    assert [e["name"] for e in data["entries"]] == ["smc_ndo", "tuned-smc_ndo"]
    assert {c["plants"] for c in data["cells"]} == {"nominal"}
    md = (tmp_path / "scoreboard.md").read_text()
    assert "noise seed 0" in md and "randomised test plants" not in md  # --nominal-only ran none
    capsys.readouterr()
    if importlib.util.find_spec("torch") is None:
        return
    out = tmp_path / "eval"
    assert main(["eval", "--agent", "default", "--quick", "--references", "logo", "--speed",
                 "50", "--nominal-only", "--no-figures", "--no-progress", "--out",
                 str(out)]) == 0
    data = json.loads((out / "scoreboard.json").read_text())
    entries = {e["name"]: e for e in data["entries"]}
    agent = next(e for e in entries.values() if e["kind"] == "agent")
    assert agent["agent_dir"] == "default"
    # and its base, with the agent's gains (the shipped agent's: the shipped tuned gains)
    assert any(e["kind"] in ("baseline", "tuned") and e["controller"] == agent["controller"]
               and e["gains"] == agent["gains"] for e in entries.values())
    # the agent's nominal run is agents.rollout.simulate_agent's, on the same noise (within the
    # float32 policy's rounding, which differs with the batch size; the loop carries it on)
    from agents.rollout import simulate_agent
    from agents.store import load_agent

    ref = calibrated_reference("logo", speed=50.0, time_scale=sb.quick_time_scale(50.0))
    r = simulate_agent(load_agent("default"), ref, StageParams(), seed=0)
    c = _cell(data, agent["name"], "nominal")
    assert [c["rmse_true"][a] for a in AXES] == pytest.approx(r.metrics.rmse_true * 1e6,
                                                             rel=1e-4)


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--entries", "pid,lqr"], "--entries"),
        (["--entries", "pid,,smc"], "--entries"),
        (["--gains", "no_such_gains.json"], "--gains"),
        (["--entries", "pid", "--gains", "x.json"], "--gains"),
        (["--agent", "no_such_agent_dir"], "--agent"),
        (["--speeds", "fast"], "--speeds"),
        (["--speeds", "0.5"], "--speeds"),
        (["--speeds", "101"], "--speeds"),
        (["--speeds", "nan"], "--speeds"),
        (["--speeds", "1,,5"], "--speeds"),
        (["--references", "star,,logo"], "--references"),
        (["--references", ""], "--references"),
        (["--references", "circle"], "--references"),
        (["--references", "no_such_file.csv"], "--references"),
        (["--ilc-trials", "0"], "--ilc-trials"),
        (["--name", "mine"], "--name"),
        (["--agent", "default", "--name", "a", "--name", "b"], "--name"),
    ],
)
def test_bad_input_is_one_error_line_and_exit_2(argv: list[str], flag: str,
                                                capsys: pytest.CaptureFixture) -> None:
    assert main(["scoreboard", "--quick", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("ztt: error:") and flag in err, err


def test_a_csv_with_wrong_columns_is_one_error_line(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    bad = _csv(tmp_path, columns=3)
    assert main(["scoreboard", "--quick", "--references", f"logo,{bad}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("ztt: error: --references")
    assert "expected 4 columns" in err


def test_an_interrupted_run_keeps_what_finished(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real = sb_runs.evaluate

    def evaluate(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(sb_runs, "evaluate", evaluate)
    cfg = sb.ScoreboardConfig(entries=[sb.baseline_entry("smc_ndo")], references=["logo"],
                              speeds=[20.0, 50.0], quick=True, nominal_only=True)
    data = sb.run_scoreboard(cfg, log=_quiet, progress=False)
    assert data["complete"] is False
    assert [(c["speed"], c["plants"]) for c in data["cells"]] == [(20.0, "nominal")]
    sb.write_scoreboard(data, tmp_path, figure=True)
    assert "INCOMPLETE" in (tmp_path / "scoreboard.md").read_text()
    assert json.loads((tmp_path / "scoreboard.json").read_text())["complete"] is False


def test_ilc_is_skipped_with_a_note_without_its_module(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "baselines.ilc", None)
    notes: list[str] = []
    entries = sb.default_entries(["smc_ndo", "ilc"], [], [], explicit=True, notes=notes)
    assert [e.name for e in entries] == ["smc_ndo"]
    assert len(notes) == 1 and "ilc" in notes[0] and "skipped" in notes[0]


def test_ilc_training_seeds_are_never_evaluation_seeds() -> None:
    seeds = ilc_training_seeds(46, 10)  # trials 0 (the base alone) to 10
    assert seeds.shape == (46, 11) and len(np.unique(seeds)) == seeds.size
    assert seeds.min() >= ILC_TRAINING_SEED_BASE > max(TEST_PLANT_SEEDS)


@pytest.fixture(scope="module")
def ilc_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """The default ILC entry (over the shipped tuned gains), --quick, on logo x50: its base
    is on the board, it runs in a process of its own, and the run is written with its
    figures."""
    entry = sb.ilc_entry(quick=True)
    cfg = sb.ScoreboardConfig(entries=[*sb.tuned_entries(["default"]), entry],
                              references=["logo"], speeds=[50.0], quick=True)
    data = sb.run_scoreboard(cfg, log=_quiet, progress=False)
    out = tmp_path_factory.mktemp("ilc")
    sb.write_scoreboard(data, out, figure=True)
    return data, out


def test_the_ilc_entry_records_its_base_gains_and_trials(ilc_run: tuple[dict, Path]) -> None:
    data, out = ilc_run
    rec = next(e for e in data["entries"] if e["kind"] == "ilc")
    assert rec["name"] == "ilc-tuned-smc_ndo" and rec["ilc_base"] == "tuned"
    assert rec["controller"] == "smc_ndo" and rec["gains_file"] == "default"
    assert rec["gains"] == sb.read_gains("default")["smc_ndo"]
    assert rec["trials"] == sb.ILC_QUICK_TRIALS and rec["design"] == "quick"
    assert (out / "ilc_logo.png").stat().st_size > 0
    assert "ilc-tuned-smc_ndo" in data["ilc_timings_by_speed"]
    assert set(data["ilc_timings_by_speed"]["ilc-tuned-smc_ndo"]) == {"50"}


@pytest.mark.parametrize("plants", ["nominal", "test"])
def test_an_ilc_cell_carries_its_trials_and_its_ratio_to_the_base(ilc_run: tuple[dict, Path],
                                                                  plants: str) -> None:
    data, _ = ilc_run
    c, base = _cell(data, "ilc-tuned-smc_ndo", plants), _cell(data, "tuned-smc_ndo", plants)
    ilc = c["ilc"]
    assert c["diverged"] == 0 and ilc["base"] == "tuned-smc_ndo"
    for a in AXES:
        trials = ilc["trial_rmse_measured"][a]
        assert len(trials) == sb.ILC_QUICK_TRIALS + 1 and all(v > 0 for v in trials)
        # the ratio to the base is the mean over the cell's runs of the per-run ratio; with
        # one run (nominal, --quick) it is the cells' RMSE ratio, and over the paper's
        # SMC-NDO the ILC's ratio over the base's ratio
        if plants == "nominal":
            assert c["n_runs"] == 1
            assert ilc["ratio_to_base"][a] == pytest.approx(
                c["rmse_true"][a] / base["rmse_true"][a], rel=1e-9)
            assert ilc["ratio_to_base"][a] == pytest.approx(c["ratio"][a] / base["ratio"][a],
                                                            rel=1e-9)
        assert 0 < ilc["ratio_to_base"][a] < 1.0  # logo x50: the error repeats, ILC learns it
    assert ilc["ratio_to_base_mean"] == pytest.approx(
        np.mean([ilc["ratio_to_base"][a] for a in AXES]))
    assert ilc["stopped"] in range(c["n_runs"] + 1) and ilc["worst_step"] > 0


def test_the_ilc_base_runs_when_its_row_is_not_asked_for() -> None:
    entry = sb.ilc_entry("smc", quick=True)
    cfg = sb.ScoreboardConfig(entries=[entry], references=["logo"], speeds=[50.0], quick=True,
                              nominal_only=True, ilc_process=False)  # in this process
    data = sb.run_scoreboard(cfg, log=_quiet, progress=False)
    assert [e["name"] for e in data["entries"]] == ["ilc-smc"]
    c = _cell(data, "ilc-smc", "nominal")
    assert c["ilc"]["base"] == "smc (paper gains)"
    ref = calibrated_reference("logo", speed=50.0, time_scale=sb.quick_time_scale(50.0))
    base = simulate(ref, make_controller("smc"), StageParams(), seed=0).metrics.rmse_true * 1e6
    for j, a in enumerate(AXES):
        assert c["ilc"]["ratio_to_base"][a] == pytest.approx(c["rmse_true"][a] / base[j],
                                                             rel=1e-9)


@pytest.mark.parametrize("base", ["lqr", "Tuned", ""])
def test_a_bad_ilc_base_is_one_error_line_and_exit_2(base: str,
                                                     capsys: pytest.CaptureFixture) -> None:
    assert main(["scoreboard", "--quick", "--ilc-base", base]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("ztt: error: --ilc-base"), err
    assert all(b in err for b in sb.ILC_BASES)


def test_parse_speeds_keeps_order_and_drops_repeats() -> None:
    assert sb_cli.parse_speeds("5,1,5,20") == [5.0, 1.0, 20.0]
    assert sb_cli.parse_entries("ilc,pid,PID") == ["pid", "ilc"]


def test_an_agent_row_is_named_by_its_directory_or_its_name(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture
                                                           ) -> None:
    """``--agent DIR`` names the row after DIR, ``--name`` as given; the shipped agent keeps
    its own name, and the record keeps the agent's label."""
    import shutil

    from agents.store import default_agent_path

    mine = tmp_path / "my_agent"
    shutil.copytree(default_agent_path(), mine)
    (shipped,) = sb.agent_entries(["default"])
    (e,) = sb.agent_entries([str(mine)], [shipped.name])
    assert e.name == "my_agent" and e.to_dict()["agent"] == shipped.name
    assert e.to_dict()["agent_dir"] == str(mine)
    (n,) = sb.agent_entries([str(mine)], names=["fit A"])
    assert n.name == "fit A"
    assert [x.name for x in sb.agent_entries([str(mine), str(mine)])] == ["my_agent",
                                                                         "my_agent#2"]
    out = tmp_path / "eval"
    assert main(["eval", "--agent", str(mine), "--quick", "--references", "logo", "--speeds",
                 "50", "--nominal-only", "--no-figures", "--no-progress", "--out",
                 str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| my_agent |" in printed and "smc_ndo+linear" not in printed


def test_every_terminal_table_has_its_legend(small_run: dict) -> None:
    """The printed summary explains the ratio under each table and ``*`` under the cells'."""
    text = sb.summary_text(small_run)
    blocks = [b for b in text.split("\n\n") if b.startswith("|")]
    assert len(blocks) == 2
    after = [text.split(b, 1)[1].lstrip("\n").split("\n", 1)[0] for b in blocks]
    assert all(a.startswith("Ratio: true-pose RMSE over that of SMC-NDO") for a in after)
    floor = small_run["protocol"]["noise_floor_ratio"]
    assert "`*`: at the sensor-noise floor" in after[1] and f"below {floor:g}" in after[1]
