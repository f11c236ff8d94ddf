"""``ztt bench --agent``: an untrained agent's row is its base's; a bad ``--agent`` fails early."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from agents.config import AgentConfig  # noqa: E402
from agents.env_settings import resolve_settings  # noqa: E402
from agents.layout import env_layout  # noqa: E402
from agents.rl.agent import save_agent  # noqa: E402
from agents.rl.learners import build_for_config, residual_is_zero  # noqa: E402
from agents.rl.training_env import make_training_env  # noqa: E402
from agents.rl.vec_env import native_env  # noqa: E402
from ztt.cli import main  # noqa: E402
from ztt.experiments import agent_rows  # noqa: E402

SHORT = {"learning_starts": 100, "critic_warmup": 20, "buffer_size": 5000, "batch_size": 64}
BENCH = ["bench", "--quick", "--experiments", "tracking", "--references", "star",
         "--controllers", "smc_ndo", "--seeds", "2", "--no-figures"]


def _untrained_agent(directory: Path) -> Path:
    """Save an untrained SAC agent over SMC-NDO (paper gains); its residual is exactly 0."""
    cfg = AgentConfig(algo="sac", n_envs=2, timesteps=300, episode_duration=0.1, val_curves=1,
                      val_every=200, reward_weights=(1.0, 1.0, 1.0), hyper=SHORT,
                      control_decimation=10)
    settings = resolve_settings(cfg)
    env = make_training_env(cfg, settings)
    lay = env_layout(native_env(env))
    model = build_for_config(cfg, env, lay)
    assert residual_is_zero(model)
    save_agent(directory, model, cfg, settings, lay)
    env.close()
    return directory


def test_untrained_agent_row_equals_its_base_row(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    agent = _untrained_agent(tmp_path / "agent")
    out = tmp_path / "out"
    assert main([*BENCH, "--agent", str(agent), "--out", str(out)]) == 0
    data = json.loads((out / "benchmark.json").read_text())
    base = data["tracking"]["star"]["SMC-NDO"]
    row = data["tracking_agents"]["star"]["smc_ndo+sac"]
    assert row["base"] == {"row": "SMC-NDO", "source": "the bench row"}
    # a zero residual leaves the closed loop unchanged: every metric, bit for bit
    for key in ("rmse_true", "rmse_measured", "max_error", "max_error_true", "effort_rms",
                "spread", "figure_seed", "saturation_count", "probe_out_count", "seeds"):
        assert row[key] == base[key], key
    assert row["vs_base"]["rmse_true"] == {"Z": 1.0, "theta_x": 1.0, "theta_y": 1.0}
    assert row["vs_base"]["rmse_measured"] == {"Z": 1.0, "theta_x": 1.0, "theta_y": 1.0}
    # not a Table 3 row: no paper value, not among the paper-compared controllers
    assert "paper_rmse" not in row and "smc_ndo+sac" not in data["tracking"]["star"]
    assert data["controllers"] == ["SMC-NDO"]
    assert data["agents"]["smc_ndo+sac"]["base"] == "smc_ndo"
    text = capsys.readouterr().out
    assert "Residual agents beside their base controller" in text
    assert "smc_ndo+sac" in (out / "benchmark.md").read_text()


def test_agent_with_other_gains_is_compared_with_its_own_base(tmp_path: Path) -> None:
    """The bench row has other gains than the agent's base: the base is run alone."""
    agent = _untrained_agent(tmp_path / "agent")
    gains = tmp_path / "gains.json"
    from baselines import GAINS

    g = GAINS["smc_ndo"]().to_dict()  # the paper's Table 2
    g["lambda_p"] *= 1.5
    gains.write_text(json.dumps({"smc_ndo": g}))
    out = tmp_path / "out"
    assert main([*BENCH, "--seeds", "1", "--gains", str(gains), "--agent", str(agent),
                 "--out", str(out)]) == 0
    data = json.loads((out / "benchmark.json").read_text())
    row = data["tracking_agents"]["star"]["smc_ndo+sac"]
    assert row["base"]["source"] == "run alone with the agent's gains"
    assert row["rmse_true"] == row["base"]["rmse_true"]  # zero residual: its own base
    assert row["rmse_true"] != data["tracking"]["star"]["SMC-NDO"]["rmse_true"]


def test_missing_agent_path_errors_in_one_line(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main([*BENCH, "--agent", str(tmp_path / "nope"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ztt: error: --agent") and "nope" in err and "\n" not in err
    assert not out.exists()  # nothing ran, nothing written


def test_missing_rl_extra_errors_in_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(agent_rows.importlib.util, "find_spec",
                        lambda name, *a: None if name == "torch" else real(name, *a))
    sb3 = tmp_path / "sb3"  # an SB3 agent's files (the shipped default is linear: no torch)
    sb3.mkdir()
    for name in ("agent.json", "model.zip"):
        (sb3 / name).write_text("")
    assert main([*BENCH, "--agent", str(sb3), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "'rl' extra" in err and "torch" in err


def test_bench_without_agent_does_not_import_agents() -> None:
    """An agent's modules, SB3 and torch load only for ``--agent`` (a fresh interpreter
    checks; the parser reads the choices of ``agents.config``)."""
    import subprocess
    import sys

    code = ("import sys; from ztt.experiments import bench; from ztt import cli; "
            "cli.build_parser(); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('torch', 'stable_baselines3') or m in ('agents.store', 'agents.rollout') "
            "or m.startswith('agents.rl')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]"
