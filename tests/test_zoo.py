"""The RL Baselines3 Zoo on ZTTStage-v2: the shipped hyperparameter files, a short run of
each algorithm through ``rl_zoo3.train``, ``rl_zoo3.enjoy``, ``--optimize`` with a journal
storage, and a Zoo model as a policy (its LSTM state, its normalisation, the scoreboard)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rl_zoo3")
pytest.importorskip("sb3_contrib")

import optuna  # noqa: E402
import yaml  # noqa: E402
from rl_zoo3 import train as zoo_train  # noqa: E402
from rl_zoo3.exp_manager import ExperimentManager  # noqa: E402
from rl_zoo3.utils import ALGOS  # noqa: E402

from agents.rl import zoo  # noqa: E402
from baselines import make_controller  # noqa: E402
from baselines.gains_file import default_gains_path  # noqa: E402
from ztt_env import RandomizationSpec  # noqa: E402
from ztt_env.envs import ZTTStageEnv, ZTTStageVectorEnv  # noqa: E402
from ztt_env.loop.registry import controller_by_name  # noqa: E402
from ztt_env.protocol import SPLITS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENV = zoo.ENV_ID
#: A few hundred steps with gradient steps in them: off-policy learners start learning at
#: 64 steps, PPO's rollouts are 32 steps of each env.
SMOKE_STEPS = 256
SMOKE_PARAMS = {"sac": ["learning_starts:64"], "td3": ["learning_starts:64"],
                "tqc": ["learning_starts:64"], "crossq": ["learning_starts:64"],
                "ppo": ["n_steps:32", "batch_size:64", "n_epochs:2"],
                "ppo_lstm": ["n_steps:32", "batch_size:64", "n_epochs:2"]}


def _zoo_args(algo: str, log: Path, *extra: str) -> list[str]:
    return ["--algo", algo, "--env", ENV, "--gym-packages", "ztt_env",
            "--conf-file", str(zoo.hyperparams_path(algo)), "-f", str(log), "--seed", "0",
            "--eval-freq", "-1", "--num-threads", "1", "--device", "cpu", "--verbose", "0",
            *extra]


def _train_in_process(monkeypatch: pytest.MonkeyPatch, args: list[str]) -> None:
    monkeypatch.setattr(sys, "argv", ["rl_zoo3.train", *args])
    zoo_train.train()


@pytest.mark.parametrize("algo", zoo.ZOO_ALGOS)
def test_hyperparameter_file_is_in_the_zoo_format(algo: str) -> None:
    path = ROOT / "agents" / "data" / "zoo" / f"{algo}.yml"
    assert path == zoo.hyperparams_path(algo) and algo in ALGOS
    data = yaml.safe_load(path.read_text())
    assert list(data) == [ENV]
    hp = data[ENV]
    assert hp["n_timesteps"] >= 200_000 and "policy" in hp
    assert hp["env_kwargs"] == {"base_controller": "tuned_smc_ndo", "randomize": True}
    # the Zoo's own reader and preprocessing take it
    args = type("Args", (), {})()
    mgr = ExperimentManager(args, algo, ENV, "unused", config=str(path))
    raw, _ = mgr.read_hyperparameters()
    hyper, wrapper, _, _ = mgr._preprocess_hyperparams(raw)
    assert wrapper is not None and mgr.env_kwargs["base_controller"] == "tuned_smc_ndo"
    assert "env_kwargs" not in hyper and "n_timesteps" not in hyper


def test_tuned_smc_ndo_is_smc_ndo_with_the_shipped_gains() -> None:
    gains = json.loads(default_gains_path().read_text())["gains"]["smc_ndo"]
    want = make_controller("smc_ndo", gains).pack()
    np.testing.assert_array_equal(controller_by_name("tuned_smc_ndo").pack(), want)
    env = ZTTStageEnv(base_controller="tuned_smc_ndo", randomize=True)
    assert env.config.randomize == RandomizationSpec()
    assert ZTTStageEnv(randomize=False).config.randomize is None


@pytest.mark.parametrize("split", ["train", "validation"])
def test_band_curves_draws_a_band_curve_of_the_env_split(split: str,
                                                         monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    calls = []
    real = zoo.band_references

    def spy(s, seeds, **kw):
        calls.append((s, list(seeds), kw["bands"][0].name, kw["duration"]))
        return real(s, seeds, **kw)

    monkeypatch.setattr(zoo, "band_references", spy)
    env = zoo.BandCurves(ZTTStageEnv(reference_split=split, episode_duration=0.1))
    first = [env.reset(seed=3)[0] for _ in range(2)]
    for _ in range(12):
        env.reset()
    np.testing.assert_array_equal(first[0], first[1])  # reproducible from the seed
    assert calls[0] == calls[1]
    assert all(c[0] == split and c[1][0] in SPLITS[split] and c[3] == 0.1 for c in calls)
    assert len({c[2] for c in calls}) > 1  # more than one band drawn in 14 resets


@pytest.fixture(scope="module")
def zoo_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return {"log": tmp_path_factory.mktemp("zoo")}


def _smoke_run(algo: str, zoo_runs: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> Path:
    """The short run of ``algo`` (trained once per test process)."""
    if algo not in zoo_runs:
        log = zoo_runs["log"]
        _train_in_process(monkeypatch, _zoo_args(algo, log, "-n", str(SMOKE_STEPS),
                                                 "-params", *SMOKE_PARAMS[algo]))
        zoo_runs[algo] = log / algo / f"{ENV}_1"
    return zoo_runs[algo]


@pytest.mark.parametrize("algo", zoo.ZOO_ALGOS)
def test_zoo_trains_and_saves_each_algorithm(algo: str, zoo_runs: dict[str, Path],
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    run = _smoke_run(algo, zoo_runs, monkeypatch)
    assert (run / f"{ENV}.zip").is_file() and (run / ENV / "config.yml").is_file()
    policy = zoo.load_zoo_policy(run)
    assert policy.algo == algo and policy.model.num_timesteps >= SMOKE_STEPS
    assert policy.model._n_updates > 0  # it learned, not only collected
    assert (policy._norm is not None) == (algo in ("ppo", "ppo_lstm"))  # normalize: true
    assert policy.env_kwargs == {"base_controller": "tuned_smc_ndo", "randomize": True}
    obs = ZTTStageVectorEnv(4, base_controller="tuned_smc_ndo").reset(seed=0)[0]
    a = policy(obs)
    assert a.shape == (4, 3) and np.all(np.abs(a) <= 1.0)


def test_the_zoo_commands_train_and_enjoy(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    cmd = [sys.executable, "-m", "rl_zoo3.train",
           *_zoo_args("td3", tmp_path, "-n", "200", "-params", "learning_starts:64")]
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert (tmp_path / "td3" / f"{ENV}_1" / f"{ENV}.zip").is_file()
    cmd = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "td3", "--env", ENV,
           "--gym-packages", "ztt_env", "-f", str(tmp_path), "-n", "300", "--no-render",
           "--deterministic", "--device", "cpu"]
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert f"Loading {tmp_path / 'td3' / f'{ENV}_1' / f'{ENV}.zip'}" in r.stdout


def test_zoo_optimize_with_a_journal_storage(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    storage = tmp_path / "study.log"
    monkeypatch.chdir(tmp_path)
    _train_in_process(monkeypatch, _zoo_args(
        "td3", tmp_path / "logs", "-n", "100", "--optimize", "--storage", str(storage),
        "--study-name", "ztt-td3", "--n-trials", "2", "--n-startup-trials", "1",
        "--n-evaluations", "1", "--eval-episodes", "1", "--sampler", "random",
        "--pruner", "none", "--no-optim-plots",
        "--env-kwargs", "base_controller:'tuned_smc_ndo'", "episode_duration:0.05",
        "--eval-env-kwargs", "base_controller:'tuned_smc_ndo'", "episode_duration:0.05",
        "reference_split:'validation'"))
    study = optuna.load_study(study_name="ztt-td3", storage=optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(storage))))
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == 2 and all(np.isfinite(t.value) for t in done)
    assert len({json.dumps(t.params, sort_keys=True) for t in done}) == 2


def test_a_recurrent_policy_keeps_its_state_and_starts_it_at_an_episode_start() -> None:
    from sb3_contrib import RecurrentPPO

    from agents import make_sb3_vec_env

    model = RecurrentPPO("MlpLstmPolicy", make_sb3_vec_env(2, seed=0), seed=0, device="cpu",
                         policy_kwargs={"lstm_hidden_size": 8})
    venv = ZTTStageVectorEnv(3, base_controller="tuned_smc_ndo")
    obs = [venv.reset(seed=1)[0]]
    for _ in range(12):
        obs.append(venv.step(np.zeros((3, 3), np.float32))[0])
    assert zoo.episode_starts(obs[0]).all() and not any(zoo.episode_starts(o).any()
                                                        for o in obs[1:])
    # the LSTM run by hand: state from zero at the first observation, then carried
    state, want = None, []
    for k, o in enumerate(obs):
        a, state = model.predict(o, state=state, episode_start=np.full(3, k == 0),
                                 deterministic=True)
        want.append(a)
    policy = zoo.ZooPolicy("ppo_lstm", model, {}, Path("unused.zip"))
    for _ in range(2):  # a second run of the same episodes starts afresh
        got = [policy(o) for o in obs]
        np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-6)
    stateless = [model.predict(o, deterministic=True)[0] for o in obs]
    assert not np.allclose(np.array(stateless[1:]), np.array(want[1:]))


def test_a_zoo_model_goes_on_the_scoreboard(zoo_runs: dict[str, Path],
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    from ztt.scoreboard import (
        ScoreboardConfig,
        base_entries,
        policy_entry,
        run_scoreboard,
    )

    policy = zoo.load_zoo_policy(_smoke_run("sac", zoo_runs, monkeypatch))
    kw = policy.entry_kwargs()
    gains = json.loads(default_gains_path().read_text())["gains"]["smc_ndo"]
    assert kw["base_controller"] == "smc_ndo" and kw["gains"] == gains
    mine = policy_entry(policy, name="zoo-sac", **kw)
    out = run_scoreboard(ScoreboardConfig(entries=base_entries([mine]) + [mine],
                                          references=["logo"], speeds=[1.0],
                                          nominal_only=True, quick=True,
                                          ilc_process=False), progress=False)
    names = {e["name"] for e in out["entries"]}
    assert names == {"zoo-sac", "tuned-smc_ndo"}
    cell = next(c for c in out["cells"] if c["entry"] == "zoo-sac")
    assert cell["diverged"] == 0 and np.isfinite(cell["ratio_mean"])
