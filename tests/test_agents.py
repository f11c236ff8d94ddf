"""The SB3 adapter of the native vector env, and tiny PPO / SAC runs on it."""

from __future__ import annotations

import csv
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO, SAC  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor  # noqa: E402

from agents import ZTTStageSB3VecEnv, make_sb3_vec_env  # noqa: E402
from ztt_env import StageParams  # noqa: E402
from ztt_env.envs import ZTTStageEnv, ZTTStageVectorEnv  # noqa: E402
from ztt_env.plant.packing import pack_params  # noqa: E402
from ztt_env.references import DEFAULT_AMPLITUDE, make_reference  # noqa: E402

ENV_ID = "ztt_env:ZTTStage-v2"
# A short, slow star: 0.17 s = 1701 plant samples (170 agent steps at decimation 10,
# 34 at 50), tracked by every base controller without leaving the safety bound.
REF = make_reference("star", duration=0.1, lead_in=0.05, dwell=0.02,
                     amplitude=0.1 * DEFAULT_AMPLITUDE)
N_STEPS_50 = int(np.ceil((REF.n_steps - 1) / 50))  # agent steps per episode at decimation 50


def _adapter(n: int, **kwargs) -> ZTTStageSB3VecEnv:
    return ZTTStageSB3VecEnv(ZTTStageVectorEnv(n, reference=REF, **kwargs))


@pytest.mark.parametrize("ctrl", ["pid", "smc", "smc_ndo", "none"])
def test_sb3_check_env(ctrl: str) -> None:
    env = gym.make(ENV_ID, base_controller=ctrl, reference=REF).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3's compatibility warnings count as failures
        check_env(env, warn=True)


def test_adapter_equals_dummy_vec_env_of_single_envs() -> None:
    """Same seeds, same actions: obs, rewards, dones and infos as SB3's DummyVecEnv.

    A tight ``error_bound`` ends episodes every ~10 steps at different times
    for different sub-envs, so the check crosses several staggered resets.
    """
    n, kw = 3, {"reference": REF, "base_controller": "pid", "error_bound": 2e-6,
                "residual_scale": 0.5}
    venv = ZTTStageSB3VecEnv(ZTTStageVectorEnv(n, **kw))
    dummy = DummyVecEnv([lambda: ZTTStageEnv(**kw) for _ in range(n)])
    assert venv.seed(10) == dummy.seed(10) == [10, 11, 12]
    ov, od = venv.reset(), dummy.reset()
    assert ov.dtype == np.float32 and ov.shape == (n, venv.observation_space.shape[0])
    assert np.array_equal(ov, od)
    rng = np.random.default_rng(1)
    n_done, staggered, n_term = 0, False, 0
    for _ in range(45):
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        ov, rv, dv, iv = venv.step(a)
        od, rd, dd, id_ = dummy.step(a)
        assert np.array_equal(ov, od)
        assert rv.dtype == rd.dtype == np.float32 and np.array_equal(rv, rd)
        assert np.array_equal(dv, dd)
        for i in range(n):
            assert iv[i]["TimeLimit.truncated"] == id_[i]["TimeLimit.truncated"]
            assert ("terminal_observation" in iv[i]) == bool(dv[i])
            if dv[i]:
                assert np.array_equal(iv[i]["terminal_observation"],
                                      id_[i]["terminal_observation"])
                # (NaN RMSEs of episodes ended in the lead-in compare equal here)
                np.testing.assert_equal(iv[i]["episode_metrics"], id_[i]["episode_metrics"])
                assert iv[i]["episode_metrics"]["ended_early"] == (
                    iv[i]["episode_metrics"]["n_samples"] == 0)
                # same-step reset: the returned obs starts the next episode
                assert venv.venv.task.k[i] == 0 and np.all(ov[i, -3:] == 0.0)
                assert not np.array_equal(ov[i], iv[i]["terminal_observation"])
                n_term += not iv[i]["TimeLimit.truncated"]
        n_done += int(dv.sum())
        staggered |= bool(dv.any() and not dv.all())
    assert n_done >= 6 and staggered and n_term == n_done  # all are terminations here


def test_truncation_matches_native_next_step_env() -> None:
    """At the end of the reference: done, TimeLimit.truncated, and the native env's obs."""
    n = 2
    venv = _adapter(n, control_decimation=50)
    native = ZTTStageVectorEnv(n, reference=REF, control_decimation=50)
    venv.seed(3)
    assert np.array_equal(venv.reset(), native.reset(seed=3)[0])
    a = np.full((n, 3), 0.3, np.float32)
    for t in range(N_STEPS_50):
        ov, rv, dv, iv = venv.step(a)
        on, rn, term, trunc, info = native.step(a)
        assert np.array_equal(rv, rn.astype(np.float32))
        if t < N_STEPS_50 - 1:
            assert not dv.any() and np.array_equal(ov, on)
            assert not any(x["TimeLimit.truncated"] for x in iv)
    assert dv.all() and trunc.all() and not term.any()
    for i in range(n):
        assert iv[i]["TimeLimit.truncated"] is True
        assert np.array_equal(iv[i]["terminal_observation"], on[i])
        assert iv[i]["episode_metrics"] == info["episode_metrics"][i]
        assert iv[i]["episode_metrics"]["n_samples"] > 0
    on, rn, *_ = native.step(a)  # the native env's reset step (action ignored)
    assert np.all(rn == 0.0) and np.array_equal(ov, on)
    for _ in range(5):  # the next episodes go on alike
        ov, rv, *_ = venv.step(a)
        on, rn, *_ = native.step(a)
        assert np.array_equal(ov, on) and np.array_equal(rv, rn.astype(np.float32))


def test_vec_monitor_sees_episodes() -> None:
    venv = make_sb3_vec_env(2, seed=0, reference=REF, control_decimation=50)
    assert isinstance(venv, VecMonitor) and isinstance(venv.unwrapped, ZTTStageSB3VecEnv)
    venv.reset()
    total = np.zeros(2)
    for _ in range(N_STEPS_50):
        _, r, d, infos = venv.step(np.zeros((2, 3), np.float32))
        total += r
    assert d.all()
    for i in range(2):
        ep = infos[i]["episode"]
        assert ep["l"] == N_STEPS_50
        assert ep["r"] == pytest.approx(total[i], rel=1e-5)
        assert ep["r"] == pytest.approx(infos[i]["episode_metrics"]["return"], rel=1e-5)


def test_seed_options_and_attribute_contract() -> None:
    venv = _adapter(2)
    zero = np.zeros((2, 3), np.float32)
    assert venv.seed(5) == [5, 6]
    venv.reset()
    assert venv.reset_infos == [{}, {}] and venv._seeds == [None, None]
    first = venv.step(zero)[0]
    venv.seed(5)
    venv.reset()
    assert np.array_equal(venv.step(zero)[0], first)  # same seed, same noise
    venv.reset()  # seeds are used once: fresh noise now
    assert not np.array_equal(venv.step(zero)[0], first)
    venv.set_options({"unused": 1})
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['unused'\]; allowed"):
        venv.reset()
    plant = StageParams().replace(noise_std=0.0)
    venv.set_options({"plant_params": plant})
    venv.reset()
    assert venv._options == [{}, {}]  # options are used once, as seeds
    assert np.array_equal(venv.venv.task.batch.pp[1], pack_params(plant))
    other = StageParams().randomize(1000)
    venv.set_options([{"plant_params": other}, {}])  # per sub-env: merged into lists
    venv.reset()
    assert np.array_equal(venv.venv.task.batch.pp[0], pack_params(other))
    assert np.array_equal(venv.venv.task.batch.pp[1], pack_params(StageParams()))
    assert venv.get_attr("num_envs") == [2, 2] and venv.get_attr("config", 1)[0].reference is REF
    assert venv.render_mode is None and venv.env_is_wrapped(gym.Wrapper) == [False, False]
    venv.set_attr("tag", 7)
    assert venv.venv.tag == 7 and venv.env_method("reset_members", np.ones(2, bool))[0].shape \
        == (2, venv.observation_space.shape[0])
    with pytest.raises(ValueError, match=r"share one native ZTTStageVectorEnv.*\[1\]"):
        venv.set_attr("tag", 8, indices=[1])
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")


def test_bad_input() -> None:
    venv = _adapter(2)
    with pytest.raises(RuntimeError, match=r"call reset\(\) before"):
        venv.step(np.zeros((2, 3), np.float32))
    venv.reset()
    with pytest.raises(ValueError, match=r"non-finite value nan"):
        venv.step(np.array([[0.0, 0.0, 0.0], [0.0, np.nan, 0.0]], np.float32))
    with pytest.raises(ValueError, match=r"actions have shape \(3,\), expected .*\(2, 3\)"):
        venv.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match=r"actions have shape \(2, 4\)"):
        venv.step(np.zeros((2, 4), np.float32))
    with pytest.raises(TypeError, match="must be a ZTTStageVectorEnv"):
        ZTTStageSB3VecEnv(ZTTStageEnv())
    with pytest.raises(ValueError, match=r"mask must be a bool array of shape \(2,\)"):
        venv.venv.reset_members(np.array([0, 1]))


@pytest.mark.parametrize("algo", ["PPO", "SAC"])
def test_tiny_training_run(algo: str, tmp_path) -> None:
    import torch

    torch.set_num_threads(1)  # tiny nets; avoid oversubscribing the xdist workers
    n, steps = 4, 384
    env = make_sb3_vec_env(n, seed=0, reference=REF, control_decimation=50)
    common = {"policy_kwargs": {"net_arch": [32, 32]}, "device": "cpu", "seed": 0, "verbose": 0}
    if algo == "PPO":
        model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=2, **common)
        loss_keys = ["train/loss", "train/value_loss"]
    else:
        model = SAC("MlpPolicy", env, learning_starts=64, batch_size=32, buffer_size=2000,
                    train_freq=1, gradient_steps=1, **common)
        loss_keys = ["train/actor_loss", "train/critic_loss"]
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(total_timesteps=steps, log_interval=1)
    assert model.num_timesteps >= steps
    assert len(model.ep_info_buffer) >= n  # VecMonitor episodes reached SB3
    with open(tmp_path / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    losses = [float(r[k]) for r in rows for k in loss_keys if r.get(k)]
    assert losses and np.all(np.isfinite(losses))
    assert all(np.all(np.isfinite(p.detach().numpy())) for p in model.policy.parameters())
    obs = env.reset()
    for deterministic in (True, False):
        action, _ = model.predict(obs, deterministic=deterministic)
        assert action.shape == (n, 3) and np.all(np.abs(action) <= 1.0)


def test_the_default_lookahead_looks_10_to_50_ms_ahead_at_any_agent_rate() -> None:
    """The agent's lookahead is set in plant time: 5 samples 10 ms apart, whether the
    agent acts every plant sample (its default) or every 10 (the env's default)."""
    from agents.config import AgentConfig
    from agents.env_settings import resolve_settings
    from agents.rl.training_env import make_training_env
    from agents.rl.vec_env import native_env

    for decimation, spacing in ((1, 100), (10, 10), (3, 33)):
        cfg = AgentConfig(control_decimation=decimation, n_envs=1, episode_duration=0.1,
                          reward_weights=(1.0, 1.0, 1.0))
        assert cfg.lookahead == (5, spacing)
        venv = native_env(make_training_env(cfg, resolve_settings(cfg)))
        offsets = np.asarray(venv.task.la_offsets) * 1e-4  # [s] at the plant's 10 kHz
        np.testing.assert_allclose(offsets, spacing * decimation * 1e-4 * np.arange(1, 6))
        if decimation in (1, 10):
            np.testing.assert_allclose(offsets, [0.01, 0.02, 0.03, 0.04, 0.05])
    assert AgentConfig(lookahead=(3, 4)).lookahead == (3, 4)  # given: kept as it is
    assert AgentConfig().replace(control_decimation=10).lookahead == (5, 10)
    assert AgentConfig(lookahead=(3, 4)).replace(control_decimation=10).lookahead == (3, 4)
