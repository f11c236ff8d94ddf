"""Every error a ``ztt`` user can trigger is one line in the words of the command line.

The line is ``ztt: error: <flag>: ...`` (exit code 2): it names the flag as typed
(``--plants``, not the config field ``n_plants``), a bad value reads ``'x' is
not allowed; allowed: ...``, and a list of allowed values holds each once.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from ztt.args import user_message
from ztt.cli import main

#: Config fields a message must not name (the CLI's flags stand for them).
FIELDS = ("n_plants", "n_trials", "n_references", "n_validation", "top_k", "cvar_alpha",
          "band_limit", "n_envs", "val_every", "control_decimation", "residual_scale",
          "reference_options", "sweep_s", "amplitude_v", "seed=", "seeds=", "features=",
          "init=", "curves=", "speed=", "timesteps=", "Traceback")

CASES = [
    # (argv, the line after "ztt: error: ")
    (["tune", "smc_ndo", "--plants", "0"], "--plants: 0 is not allowed; allowed: an integer >= 1"),
    (["tune", "smc_ndo", "--n-trials", "0"],
     "--n-trials: 0 is not allowed; allowed: an integer >= 1"),
    (["tune", "smc_ndo", "--n-trials", "x"],
     "--n-trials: 'x' is not allowed; allowed: an integer >= 1"),
    (["tune", "smc_ndo", "--seed", "-1"],
     "--seed: -1 is not allowed; allowed: an integer in [0, 4294967295]"),
    (["tune", "smc_ndo", "--cvar", "2"],
     "--cvar: '2' is not allowed; allowed: a finite number in (0, 1], or none"),
    (["tune", "smc_ndo", "--band-limit", "0"],
     "--band-limit: '0' is not allowed; allowed: a finite number > 0, or none"),
    (["tune", "smc_ndo", "--timeout", "-1"],
     "--timeout: '-1' is not allowed; allowed: a finite number > 0 [s]"),
    (["tune", "smc_ndo", "--workers", "0"],
     "--workers: 0 is not allowed; allowed: an integer >= 1"),
    (["tune", "smc_ndo", "--top-k", "0"], "--top-k: 0 is not allowed; allowed: an integer >= 1"),
    (["tune", "smc_ndo", "--sampler", "annealing"],
     "--sampler: 'annealing' is not allowed; allowed: tpe, gp, cmaes, random"),
    (["tune", "smc_ndo", "--pruner", "x"],
     "--pruner: 'x' is not allowed; allowed: bound, none, wilcoxon, median"),
    (["tune", "lqr"], "CONTROLLER: 'lqr' is not allowed; allowed: pid, smc, smc_ndo"),
    (["train", "--seed", "-1"],
     "--seed: -1 is not allowed; allowed: an integer in [0, 4294967295]"),
    (["train", "--seed", "4294967296"],
     "--seed: 4294967296 is not allowed; allowed: an integer in [0, 4294967295]"),
    (["train", "--features", "bogus"],
     "--features: 'bogus' is not allowed; allowed: all, reference"),
    (["train", "--algo", "a2c"], "--algo: 'a2c' is not allowed; allowed: sac, td3, ppo, linear"),
    (["train", "--base", "lqr"], "--base: 'lqr' is not allowed; allowed: smc_ndo, smc, pid, none"),
    (["train", "--curves", "x"],
     "--curves: 'x' is not allowed; allowed: bands+moves, bands, single"),
    (["train", "--init", "x"], "--init: 'x' is not allowed; allowed: lstsq, zero"),
    (["train", "--hysteresis", "yes"], "--hysteresis: 'yes' is not allowed; allowed: on, off"),
    (["train", "--algo", "sac", "--hysteresis", "off"],
     "--hysteresis applies to --algo linear (a new fit), not to --algo sac: drop it or "
     "choose the linear agent"),
    (["train", "--algo", "sac", "--base", "pid", "--base-law", "default"],
     "--base pid conflicts with --base-law default, a law over smc_ndo: drop --base"),
    (["train", "--base-law", "default"],
     "--base-law applies to --algo sac|td3|ppo, not to --algo linear (the default): the "
     "linear fit has no RL stage; drop it or choose an SB3 learner"),
    (["train", "--algo", "sac", "--base-law", "no/such/dir"],
     "--base-law: no linear agent in 'no/such/dir' (no linear.json); give the directory of a "
     "`ztt train --algo linear` agent or 'default'"),
    (["train", "--algo", "sac", "--base-law", "default", "--gains", "paper"],
     "--gains conflicts with --base-law: the law's base keeps the gains it was fitted over; "
     "drop one of them"),
    (["train", "--timesteps", "0"], "--timesteps: 0 is not allowed; allowed: an integer >= 1"),
    (["train", "--n-envs", "0"], "--n-envs: 0 is not allowed; allowed: an integer >= 1"),
    (["train", "--residual-scale", "-1"],
     "--residual-scale: '-1' is not allowed; allowed: 1 or 3 comma-separated finite numbers "
     ">= 0 [effort units]"),
    (["info", "--seed", "-1"], "--seed: -1 is not allowed; allowed: an integer >= 0"),
    (["bench", "--seed", "x"], "--seed: 'x' is not allowed; allowed: an integer >= 0"),
    (["bench", "--seeds", "0"], "--seeds: 0 is not allowed; allowed: an integer >= 1"),
    (["bench", "--speed", "0"],
     "--speed: '0' is not allowed; allowed: a finite number in [1, 100]"),
    (["bench", "--controllers", "lqr"],
     "--controllers: 'lqr' is not allowed; allowed: pid, smc, smc_ndo"),
    (["bench", "--experiments", "x"],
     "--experiments: 'x' is not allowed; allowed: sysid, resolution, tracking, hysteresis"),
    (["bench", "--references", "x"],
     "--references: 'x' is not allowed; allowed: star, logo, spiral, staircase, sine, "
     "chirp, random or a path to a .csv file"),
    (["sysid", "--sweep", "0"],
     "--sweep: '0' is not allowed; allowed: a finite number in [1, 600] [s]"),
    (["sysid", "--amplitude", "0"],
     "--amplitude: '0' is not allowed; allowed: a finite number > 0 [V]"),
    (["calibrate", "--references", "x"],
     "--references: 'x' is not allowed; allowed: star, logo, spiral"),
    (["calibrate", "--tol", "0"], "--tol: '0' is not allowed; allowed: a finite number > 0"),
    (["scoreboard", "--entries", "x"],
     "--entries: 'x' is not allowed; allowed: pid, smc, smc_ndo, tuned, agent, ilc, twin"),
    (["scoreboard", "--speeds", "0"],
     "--speeds: '0' is not allowed; allowed: numbers in [1, 100] (×k divides the "
     "calibrated reference's duration by k)"),
    (["scoreboard", "--ilc-speeds", "0"],
     "--ilc-speeds: '0' is not allowed; allowed: numbers in [1, 100] (×k divides the "
     "calibrated reference's duration by k)"),
    (["scoreboard", "--speeds", "1", "--ilc-speeds", "5"],
     "--ilc-speeds: none of 5 is in --speeds 1; allowed: speeds of --speeds, or all"),
    (["scoreboard", "--ilc-base", "x"],
     "--ilc-base: 'x' is not allowed; allowed: pid, smc, smc_ndo, tuned"),
    (["scoreboard", "--ilc-trials", "0"],
     "--ilc-trials: 0 is not allowed; allowed: an integer >= 1"),
    (["scoreboard", "--references", "x"],
     "--references: 'x' is not allowed; allowed: logo, spiral, star or a .csv file (columns "
     "t, Z_um, theta_x_urad, theta_y_urad)"),
    (["compare", "--gains", "default", "--controller", "lqr"],
     "--controller: 'lqr' is not allowed; allowed: pid, smc, smc_ndo"),
]


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("ztt: error: "), err
    return err[0].removeprefix("ztt: error: ")


def _check_words(line: str) -> None:
    for f in FIELDS:
        assert f not in line, (f, line)
    m = re.search(r"allowed: (.*)$", line)
    if m and "," in m[1]:
        items = [x.strip() for x in re.split(r",| or ", m[1].split(" (")[0])]
        assert len(items) == len(set(items)), line


@pytest.mark.parametrize("argv, want", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_bad_value_is_one_line_naming_the_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              argv: list[str], want: str) -> None:
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    line = _error_line(capsys)
    assert line == want
    _check_words(line)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text, key", [
    ('{"seed": 1}', "'seed'"), ('{"duration": 1}', "'duration'"), ('{"bogus": 1}', "'bogus'"),
])
def test_reference_options_unknown_key(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       text: str, key: str) -> None:
    assert main(["train", "--reference-options", text, "--out", str(tmp_path / "o")]) == 2
    line = _error_line(capsys)
    assert line == (f"--reference-options: key {key} is not allowed; allowed keys: amplitude, "
                    "kind, max_freq, min_freq, min_scale, n_components, ramp, spacing")


@pytest.mark.parametrize("text, part", [
    ("notjson", "--reference-options: 'notjson' is not JSON"),
    ("[1]", "--reference-options: '[1]' is not allowed; allowed: a JSON object of amplitude"),
    ('{"max_freq": -1}', "--reference-options: max_freq=-1 must be a finite number >= 0.05"),
    ('{"kind": "x"}', "--reference-options: kind 'x' is not allowed; allowed: sines, moves"),
])
def test_reference_options_bad_value(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     text: str, part: str) -> None:
    assert main(["train", "--reference-options", text, "--out", str(tmp_path / "o")]) == 2
    assert _error_line(capsys).startswith(part)


@pytest.mark.parametrize("argv, flag", [
    (["--timesteps", "1000"], "--timesteps"), (["--n-envs", "4"], "--n-envs"),
    (["--features", "reference"], "--features"), (["--init", "zero"], "--init"),
    (["--val-every", "10"], "--val-every"), (["--resume"], "--resume"),
])
@pytest.mark.parametrize("algo", [[], ["--algo", "linear"]])
def test_linear_refuses_rl_only_flags(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      argv: list[str], flag: str, algo: list[str]) -> None:
    out = tmp_path / "o"
    assert main(["train", *algo, *argv, "--out", str(out)]) == 2
    line = _error_line(capsys)
    if flag == "--resume" and not algo:  # the default learner: no SB3 run in --out to resume
        assert line.startswith("--resume: no run in")
        return
    assert line.startswith(f"{flag} applies to --algo sac|td3|ppo, not to --algo linear"), line
    assert not out.exists()


def test_user_message_maps_fields_to_flags() -> None:
    table = {"n_plants": "--plants", "seed": "--seed"}
    assert user_message("n_plants=0 must be an integer >= 1", table) == (
        "--plants: 0 is not allowed; allowed: an integer >= 1")
    assert user_message("features='x'; allowed: ['all', 'reference', 'all']",
                        {"features": "--features"}) == (
        "--features: 'x' is not allowed; allowed: all, reference")
    assert user_message("--resume: seed=5 differs from the run (seed=0)", table) == (
        "--resume: --seed 5 differs from the run (--seed 0)")


@pytest.mark.parametrize("argv, want", [
    (["tune", "smc_ndo", "--storage", "bogus://x"], "--storage: malformed storage URL"),
    (["tune", "smc_ndo", "--multi-objective", "effort", "--pruner", "median"],
     "--pruner: 'median' cannot prune a multi-objective study"),
    (["bench", "--speed", "5", "--references", "sine"], "--speed: 5 applies to"),
    (["bench", "--references", "star,star"], "--references: ['star', 'star'] would share"),
    (["calibrate", "--references", "star,star"], "--references: references ['star', 'star'] "
                                                 "repeat"),
    (["compare", "--gains", "default", "--controller", "pid"],
     "--gains: 'default' has no gains for 'pid'; it has smc_ndo"),
    (["train", "--resume", "--force"], "--resume and --force conflict"),
])
def test_relational_errors_name_the_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         argv: list[str], want: str) -> None:
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    line = _error_line(capsys)  # one line: no warning of a library before it
    assert line.startswith(want), line
    _check_words(line)


def test_a_storage_file_in_a_missing_directory_creates_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("optuna")
    for spec in (f"sqlite:///{tmp_path}/no/such/dir/x.db", f"{tmp_path}/no/such/dir/x.journal"):
        assert main(["tune", "smc_ndo", "--storage", spec, "--out", str(tmp_path / "o")]) == 2
        line = _error_line(capsys)
        assert line.startswith("--storage: directory ") and "does not exist" in line, line
        assert not (tmp_path / "no").exists()  # nothing outside --out


def test_an_unreachable_database_is_one_line_without_warnings(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("psycopg")
    url = "postgresql://ztt@127.0.0.1:1/ztt"  # port 1: refused at once
    assert main(["tune", "smc_ndo", "--storage", url, "--out", str(tmp_path / "o")]) == 2
    line = _error_line(capsys)  # one line: no ExperimentalWarning before it
    assert line.startswith(f"--storage: cannot open storage {url!r}"), line


def test_a_ragged_csv_names_the_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = tmp_path / "ragged.csv"
    csv.write_text("t,Z_um,theta_x_urad,theta_y_urad\n0,0,0,0\n0.1,1,2\n0.2,0,0,0\n")
    for cmd in (["bench", "--experiments", "tracking", "--quick"], ["scoreboard", "--quick"]):
        assert main([*cmd, "--references", str(csv), "--out", str(tmp_path / "o")]) == 2
        line = _error_line(capsys)
        assert line == (f"--references: {csv}, line 3: expected 4 columns (t, Z_um, "
                        "theta_x_urad, theta_y_urad), got 3"), line
        assert not (tmp_path / "o").exists()


def test_an_array_for_a_reference_points_to_from_array() -> None:
    import numpy as np

    from baselines import make_controller, simulate
    from ztt_env import StageParams

    with pytest.raises(ValueError, match=r"got ndarray; an array of poses .*from_array"):
        simulate(np.zeros((100, 2)), make_controller("pid"), StageParams(), seed=0)
