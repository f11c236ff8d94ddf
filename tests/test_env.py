"""The Gymnasium env and its native vector env."""

from __future__ import annotations

import dataclasses
import inspect
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from baselines import make_controller, simulate
from ztt_env import StageParams
from ztt_env.envs import ZTTStageEnv, ZTTStageVectorEnv
from ztt_env.envs.task import TaskConfig
from ztt_env.references import DEFAULT_AMPLITUDE, make_reference

ENV_ID = "ztt_env:ZTTStage-v2"


@pytest.mark.parametrize("ctrl", ["pid", "smc", "smc_ndo", "none"])
def test_gymnasium_check_env(ctrl: str) -> None:
    env = gym.make(ENV_ID, base_controller=ctrl, episode_duration=0.5).unwrapped
    check_env(env, skip_render_check=True)


def test_one_observation_layout_for_every_base() -> None:
    """One env id, one observation space: the NDO slot is 0 for a base without an NDO, and
    a base with a linear residual law observes as its base does."""
    from baselines import LinearResidual

    lin = LinearResidual(make_controller("pid"), np.zeros((3, 6)), 1.0, (100,))
    shapes = {b if isinstance(b, str) else b.name: gym.make(ENV_ID, base_controller=b)
              .observation_space.shape for b in ["pid", "smc", "smc_ndo", "none", lin]}
    assert set(shapes.values()) == {(30,)}, shapes
    env = gym.make(ENV_ID, base_controller="pid", episode_duration=0.2)
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        obs, *_ = env.step(np.zeros(3, np.float32))
    assert np.all(obs[9:12] == 0.0) and np.any(obs[6:9] != 0.0)


def test_zero_action_reproduces_closed_loop_runner() -> None:
    ref = make_reference("star", duration=1.0)
    env = ZTTStageEnv(reference=ref, base_controller="smc_ndo")
    env.reset(seed=3)
    n_agent = 500
    for _ in range(n_agent):
        env.step(np.zeros(3, np.float32))
    seed = int(env.task.noise_seed[0])
    res = simulate(ref, make_controller("smc_ndo"), StageParams(), seed=seed)
    k = n_agent * env.task.decim
    assert np.array_equal(env.task.batch.st.x[0], res.q_true[k])
    assert np.array_equal(env.task.batch.st.q_meas[0], res.q_meas[k])


def test_same_seed_same_rollout_and_pickle() -> None:
    def rollout(env: ZTTStageEnv, seed: int) -> np.ndarray:
        obs, _ = env.reset(seed=seed)
        out = [obs]
        rng = np.random.default_rng(0)
        for _ in range(50):
            obs, *_ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
            out.append(obs)
        return np.array(out)

    a = rollout(ZTTStageEnv(), 5)
    b = rollout(ZTTStageEnv(), 5)
    c = rollout(ZTTStageEnv(), 6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    env = pickle.loads(pickle.dumps(ZTTStageEnv()))
    assert np.array_equal(rollout(env, 5), a)


def test_native_vector_env_equals_single_envs() -> None:
    n = 3
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        reference="spiral")
    assert isinstance(venv.unwrapped, ZTTStageVectorEnv)
    singles = [ZTTStageEnv(reference="spiral") for _ in range(n)]
    ov, _ = venv.reset(seed=10)
    os_ = np.stack([e.reset(seed=10 + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(ov, os_)
    rng = np.random.default_rng(1)
    for _ in range(30):
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        ov, rv, _, _, iv = venv.step(a)
        outs = [e.step(a[i]) for i, e in enumerate(singles)]
        assert np.array_equal(ov, np.stack([o[0] for o in outs]))
        assert np.array_equal(rv, np.array([o[1] for o in outs]))
        # Gymnasium vector info layout
        for key in ("error_true_rms_m_rad", "error_measured_rms_m_rad"):
            assert iv[key].shape == (n, 3) and iv[f"_{key}"].all()
            assert np.array_equal(iv[key], np.stack([o[4][key] for o in outs]))


def test_vector_env_next_step_autoreset() -> None:
    ref = make_reference("star", duration=1.0)
    venv = ZTTStageVectorEnv(num_envs=2, reference=ref, control_decimation=1000)
    venv.reset(seed=0)
    n_needed = int(np.ceil((ref.n_steps - 1) / 1000))
    for _ in range(n_needed - 1):
        _, _, term, trunc, _ = venv.step(np.zeros((2, 3)))
        assert not (term | trunc).any()
    _, _, term, trunc, info = venv.step(np.zeros((2, 3)))
    assert trunc.all() and not term.any() and info["episode_metrics"][0]["n_samples"] > 0
    assert info["_episode_metrics"].tolist() == [True, True]
    assert info["episode_metrics"].dtype == object and info["episode_metrics"].shape == (2,)
    obs, rew, term, trunc, info = venv.step(np.ones((2, 3)))  # the reset step
    assert np.all(rew == 0.0) and not (term | trunc).any()
    assert np.all(venv.task.k == 0)
    # each episode is reported once, and the reset step reports no step of its own
    assert "episode_metrics" not in info
    assert not info["_error_true_rms_m_rad"].any() and not info["_error_measured_rms_m_rad"].any()
    _, _, _, _, info = venv.step(np.zeros((2, 3)))
    assert info["_error_true_rms_m_rad"].all() and "episode_metrics" not in info


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"reference": "circle"}, r"unknown reference 'circle'"),
        ({"base_controller": "lqr"}, r"unknown controller 'lqr'"),
        ({"residual_scale": -1.0}, r"residual_scale=-1\.0"),
        ({"control_decimation": 0}, r"control_decimation=0"),
        ({"reward_pose": "both"}, r"unknown reward_pose 'both'; allowed: true, measured"),
    ],
)
def test_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ZTTStageEnv(**kwargs)


def test_vector_env_rejects_render_mode() -> None:
    with pytest.raises(ValueError, match="render_mode='rgb_array': the vector env does not"):
        ZTTStageVectorEnv(num_envs=2, render_mode="rgb_array")


def test_nan_action_raises() -> None:
    env = ZTTStageEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"non-finite value nan"):
        env.step(np.array([0.0, np.nan, 0.0], np.float32))


def test_render_rgb_array() -> None:
    env = ZTTStageEnv(render_mode="rgb_array", episode_duration=0.5)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(3, np.float32))
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8


# ------------------------------------------------------------------ the env's API
@pytest.mark.parametrize("cls", [ZTTStageEnv, ZTTStageVectorEnv])
def test_constructor_lists_its_arguments(cls: type) -> None:
    """``help()`` / ``inspect.signature`` show every argument, with TaskConfig's defaults."""
    params = inspect.signature(cls).parameters
    defaults = {f.name: f.default for f in dataclasses.fields(TaskConfig) if f.init}
    for name, default in defaults.items():
        assert name in params and params[name].default == default, name
    with pytest.raises(ValueError, match=r"unknown argument\(s\) \['resdual_scale'\]; valid: "
                                         r"\['render_mode', 'reference', .*'error_bound'\]"):
        cls(resdual_scale=1.0)


def test_gym_make_passes_unknown_arguments_to_the_clear_error() -> None:
    with pytest.raises(ValueError, match=r"unknown argument\(s\) \['n_ref_bank'\]"):
        gym.make(ENV_ID, n_ref_bank=4)


def test_reset_options_reference_for_one_episode() -> None:
    """``options["reference"]`` replaces the random curve for that episode only."""
    ref = make_reference("star", duration=0.2, lead_in=0.05, dwell=0.02,
                         amplitude=0.1 * DEFAULT_AMPLITUDE)
    env = ZTTStageEnv(base_controller="smc_ndo")
    env.reset(seed=1, options={"reference": ref})
    assert env.task.reference(0) is ref
    for _ in range(40):
        assert not env.step(np.zeros(3))[2]
    res = simulate(ref, make_controller("smc_ndo"), StageParams(),
                   seed=int(env.task.noise_seed[0]))
    assert np.array_equal(env.task.batch.st.x[0], res.q_true[40 * env.task.decim])
    env.reset()
    assert env.task.reference(0).name == "random"


def test_vector_reset_options_put_many_plants_in_one_batch() -> None:
    """A list of ``plant_params`` gives sub-env i plant i: each equals simulate() on it."""
    ref = make_reference("spiral", duration=0.1, lead_in=0.05, dwell=0.02)
    plants = [StageParams().randomize(s) for s in (1000, 1001, 1002)]
    venv = ZTTStageVectorEnv(3, reference="random", base_controller="pid")
    venv.reset(seed=4, options={"reference": ref, "plant_params": plants})
    n_steps = 30
    for _ in range(n_steps):
        assert not venv.step(np.zeros((3, 3)))[2].any()
    for i, p in enumerate(plants):
        res = simulate(ref, make_controller("pid"), p, seed=int(venv.task.noise_seed[i]))
        assert np.array_equal(venv.task.batch.st.x[i], res.q_true[n_steps * venv.task.decim])
    # an autoreset returns a sub-env to the configured random curves, nominal plant
    venv.reset_members(np.array([True, False, False]))
    assert venv.task.reference(0).name == "random" and venv.task.reference(1) is ref


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"seed": 3}, r"unknown reset option\(s\) \['seed'\]; allowed: \['reference', "
                      r"'plant_params'\]"),
        ({"plant_params": [StageParams()] * 2}, r"a list of 2; give one value or a list of "
                                                r"num_envs=3"),
        ({"plant_params": "nominal"}, r"must be a StageParams"),
        ({"reference": "random"}, r"reference='random' is not a fixed reference"),
        ({"reference": "circle"}, r"unknown reference 'circle'"),
    ],
)
def test_bad_reset_options(options: dict, match: str) -> None:
    venv = ZTTStageVectorEnv(3)
    with pytest.raises(ValueError, match=match):
        venv.reset(seed=0, options=options)


def test_reference_or_controller_at_another_dt_is_rejected() -> None:
    ref = make_reference("star", duration=0.2, dt=2e-4)
    with pytest.raises(ValueError, match=r"reference dt=0\.0002 s differs from the plant's"):
        ZTTStageEnv(reference=ref)
    with pytest.raises(ValueError, match=r"base_controller dt=0\.0002 s differs"):
        ZTTStageEnv(base_controller=make_controller("pid", dt=2e-4))
    env = ZTTStageEnv()
    with pytest.raises(ValueError, match=r"reference dt=0\.0002 s differs"):
        env.reset(options={"reference": ref})
