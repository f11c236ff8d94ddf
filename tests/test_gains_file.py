"""The one reader of gains files and the shipped tuned gains (``--gains default``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from baselines import PIDGains, SMCNDOGains
from baselines.gains_file import (
    default_gains_path,
    gains_file_metadata,
    read_gains,
    read_gains_file,
)
from ztt.cli import main
from ztt_env import __version__


def _write(tmp_path: Path, data: object, name: str = "g.json") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def test_the_shipped_gains_are_read_as_default_and_record_how_they_were_made():
    assert default_gains_path().is_file()
    name, gains = read_gains_file("default")
    assert name == "smc_ndo" and isinstance(gains, SMCNDOGains)
    assert gains != SMCNDOGains.paper()
    assert read_gains_file("default", "SMC-NDO") == (name, gains)
    made = gains_file_metadata("default")["made_by"]
    assert made["argv"][:3] == ["ztt", "tune", "smc_ndo"] and "--seed" in made["argv"]
    assert made["command"].startswith("ztt tune smc_ndo")
    assert made["ztt_version"] == __version__
    assert 0.0 < made["scores"]["chosen_validation"] < 1.0  # better than the paper's 1.0
    assert made["scores"]["paper_validation"] == pytest.approx(1.0)


def test_both_file_layouts_and_paper_spellings(tmp_path):
    g = SMCNDOGains.paper().to_dict()
    g["lambda_p"] = [40.0, 50.0, 60.0]
    bare = _write(tmp_path, {"SMC-NDO": g, "pid": PIDGains.paper().to_dict()}, "bare.json")
    tuner = _write(tmp_path, {"gains": {"smc_ndo": g}, "study": {"seed": 0}}, "tuner.json")
    both = read_gains(bare)
    assert list(both) == ["smc_ndo", "pid"] and both["smc_ndo"].lambda_p == (40.0, 50.0, 60.0)
    assert read_gains_file(tuner) == ("smc_ndo", both["smc_ndo"])
    assert gains_file_metadata(tuner) == {"study": {"seed": 0}} and gains_file_metadata(bare) == {}
    assert read_gains_file(bare, "pid") == ("pid", PIDGains.paper())


@pytest.mark.parametrize(("data", "controller", "match"), [
    ("{not json", None, "is not valid JSON"),
    ([1, 2], None, "must hold a JSON object keyed by controller"),
    ({}, None, "must hold a JSON object keyed by controller"),
    ({"lqr": {}}, None, "unknown controller 'lqr'; allowed: pid, smc, smc_ndo"),
    ({"pid": 5}, None, "'pid' must map to an object of gains, got 5"),
    ({"pid": {"kp": "fifty"}}, None, "pid.kp='fifty' must be a number"),
    ({"pid": {"kp": [1.0, 2.0]}}, None, "pid.kp=[1.0, 2.0] must be a number or a list of 3"),
    ({"smc": {"lambda_d": -1.0}}, None, "smc: gain lambda_d=-1.0 must be finite and > 0"),
    ({"pid": {"kq": 1.0}}, None, "pid: "),
    ({"pid": {}, "smc": {}}, None, "holds gains for pid, smc; name the controller"),
    ({"pid": {}}, "smc_ndo", "has no gains for 'smc_ndo'; it has pid"),
])
def test_bad_files_fail_in_one_line_naming_the_file(tmp_path, data, controller, match):
    p = _write(tmp_path, data)
    with pytest.raises(ValueError) as err:
        read_gains_file(p, controller)
    msg = str(err.value)
    assert match in msg and str(p) in msg and "\n" not in msg


def test_a_missing_file_fails_in_one_line(tmp_path):
    with pytest.raises(ValueError, match=r"gains file '.*nope.json' does not exist"):
        read_gains(tmp_path / "nope.json")


def test_bench_accepts_gains_default(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["bench", "--quick", "--experiments", "tracking", "--references", "logo",
                 "--controllers", "smc_ndo", "--seeds", "1", "--gains", "default",
                 "--no-figures", "--out", str(out)]) == 0
    data = json.loads((out / "benchmark.json").read_text())
    assert data["gains"]["SMC-NDO"] == read_gains_file("default")[1].to_dict()
    capsys.readouterr()
    assert main(["bench", "--quick", "--gains", str(tmp_path / "none.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ztt: error: --gains: gains file") and "\n" not in err


def test_train_and_compare_take_gains_default_and_refuse_a_bad_file(tmp_path, capsys):
    bad = _write(tmp_path, {"smc_ndo": {"lambda_p": "x"}})
    for argv in (["train", "--gains", str(bad), "--out", str(tmp_path / "a")],
                 ["compare", "--gains", str(bad), "--out", str(tmp_path / "c")]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("ztt: error: --gains: gains file") and "lambda_p='x'" in err
        assert "\n" not in err
    assert main(["compare", "--gains", "default", "--controller", "pid",
                 "--out", str(tmp_path / "c")]) == 2
    assert "--gains: 'default' has no gains for 'pid'" in capsys.readouterr().err


@pytest.mark.slow
def test_the_shipped_gains_are_what_their_recorded_command_makes(tmp_path):
    """Rerun the recorded ``ztt tune`` command (minutes) and compare with the shipped file.

    1000 TPE trials reach the recorded trial number only with the Optuna the file was
    made with: pyproject.toml pins its minor version and tests/test_optuna_contract.py
    checks the pin. The default ``--pruner bound`` changes no trial (it is exact).
    """
    pytest.importorskip("optuna")
    made = gains_file_metadata("default")["made_by"]
    argv = list(made["argv"][1:])
    i = argv.index("--out")
    argv[i + 1] = str(tmp_path / "tune")
    assert main([*argv, "--no-figures", "--no-progress"]) == 0
    got = json.loads((tmp_path / "tune" / "gains.json").read_text())
    want = json.loads(default_gains_path().read_text())
    assert got["study"]["chosen_trial"] == made["chosen_trial"]
    assert read_gains_file(tmp_path / "tune" / "gains.json") == read_gains_file("default")
    assert got["gains"] == want["gains"]
    assert got["study"]["scores"]["chosen_validation"] == pytest.approx(
        made["scores"]["chosen_validation"], rel=1e-9)

