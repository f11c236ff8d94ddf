"""Residual agents: zero at the start, bounded, warm-up, save/load, training, CLI errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch as th  # noqa: E402

from agents.config import AgentConfig  # noqa: E402
from agents.env_settings import resolve_settings  # noqa: E402
from agents.layout import env_layout  # noqa: E402
from agents.rl.agent import ResidualAgent, save_agent  # noqa: E402
from agents.rl.learners import actor_mean_layers, build_for_config, residual_is_zero  # noqa: E402
from agents.rl.training_env import make_training_env  # noqa: E402
from agents.rl.vec_env import native_env  # noqa: E402
from agents.rollout import agent_residuals, simulate_agent  # noqa: E402
from agents.store import load_agent  # noqa: E402
from baselines import simulate  # noqa: E402
from ztt_env.params import StageParams  # noqa: E402
from ztt_env.references import make_reference  # noqa: E402

SHORT = {"learning_starts": 100, "critic_warmup": 20, "buffer_size": 5000, "batch_size": 64,
         "init_curves": 2, "init_iters": 1}
PPO_SHORT = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}


def _cfg(algo: str = "sac", **kw) -> AgentConfig:
    base = {"algo": algo, "n_envs": 2, "timesteps": 300, "episode_duration": 0.1,
            "val_curves": 1, "val_every": 200, "reward_weights": (1.0, 1.0, 1.0),
            "control_decimation": 10,
            "hyper": PPO_SHORT if algo == "ppo" else SHORT}
    base.update(kw)
    return AgentConfig(**base)


def _agent(algo: str = "sac", **kw) -> tuple[ResidualAgent, object]:
    cfg = _cfg(algo, **kw)
    settings = resolve_settings(cfg)
    env = make_training_env(cfg, settings)
    lay = env_layout(native_env(env))
    model = build_for_config(cfg, env, lay)
    return ResidualAgent(model, cfg, settings, lay), env


def _perturb(agent: ResidualAgent, scale: float = 5.0) -> None:
    """Give the actor's mean output layer large weights (a residual pushed to the bound)."""
    g = th.Generator().manual_seed(0)
    with th.no_grad():
        for lin in actor_mean_layers(agent.model):
            lin.weight.copy_(scale * th.randn(lin.weight.shape, generator=g))
            lin.bias.copy_(scale * th.randn(lin.bias.shape, generator=g))


#: Float32 agreement of two evaluations of one policy net that may sum in another order
#: (another CPU's kernels, another batch shape): float32's eps is 1.19e-7, and a layer
#: of width w reorders a sum of w terms, an error of at most about w * eps of the sum of
#: the terms' magnitudes; with SB3's 256-wide layers and |action| <= 1 behind a tanh or
#: a clip, 1e-5 (about 84 ulps at 1.0) bounds that and is far below a real difference.
FLOAT32_POLICY_ATOL = 1e-5


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_act_is_sb3s_deterministic_predict(algo: str) -> None:
    """``ResidualAgent.act`` skips SB3's per-call checks but gives its actions, inside
    and at the bound, also after the model was put in training mode (equal within
    float32 rounding: the two may run their matrix products with other kernels)."""
    agent, _ = _agent(algo)
    _perturb(agent, 0.5)
    rng = np.random.default_rng(0)
    obs = rng.normal(0.0, 3.0, (64, agent.layout["obs_dim"])).astype(np.float32)
    want, _ = agent.model.predict(obs[:, agent.index], deterministic=True)
    got = agent.act(obs)
    np.testing.assert_allclose(got, np.asarray(want, dtype=np.float64), rtol=0,
                               atol=FLOAT32_POLICY_ATOL)
    assert np.any(np.abs(got) < 0.9) and np.any(np.abs(got) == 1.0)  # the clip is exact
    assert got.dtype == np.float64
    agent.model.policy.set_training_mode(True)
    np.testing.assert_allclose(agent.act(obs), got, rtol=0, atol=FLOAT32_POLICY_ATOL)


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_untrained_agent_is_its_base_bit_for_bit(algo: str) -> None:
    agent, _ = _agent(algo)
    assert residual_is_zero(agent.model)
    ref = make_reference("star", duration=0.3)
    got = simulate_agent(agent, ref, seed=7)
    want = simulate(ref, agent.controller(), seed=7)
    assert np.array_equal(got.q_true, want.q_true)
    assert np.array_equal(got.q_meas, want.q_meas)
    assert np.array_equal(got.metrics.rmse_true, want.metrics.rmse_true)


@pytest.mark.parametrize(("features", "size", "decimation"),
                         [("reference", 0.3, 10), ("all", 0.01, 10), ("all", 0.01, 1)])
def test_replay_equals_the_env_run(features: str, size: float, decimation: int) -> None:
    """The env's own state after the agent's run equals the replay through simulate,
    with a feed-forward and with weights on the fed-back entries (small enough that the
    loop neither diverges nor ends early), at 1 kHz and at the plant's 10 kHz."""
    from agents.rollout import replay_env

    agent, _ = _agent("sac", features=features, control_decimation=decimation)
    _perturb(agent, size)
    ref = make_reference("star", duration=0.2)
    ended: list[bool] = []
    res = agent_residuals(agent, ref, None, [3], ended=ended)
    assert np.abs(res).max() > 0 and ended == [False]
    out = simulate(ref, agent.controller(), seed=3, residual=res[0])
    # run the env again by hand, one step per agent action, and compare the final pose
    env = replay_env(agent.config, agent.env_settings, [ref], [StageParams()], [3])
    obs = env.task.observe()
    decim = env.task.decim
    m = ref.n_steps // decim - 1
    scale = np.asarray(agent.residual_scale)
    for j in range(m):
        # the agent's action on the env's observation is the replayed one (float32 policy:
        # within its rounding); the env is then driven by the replayed action itself, so
        # the float64 loop is compared exactly
        recorded = res[0][j * decim] / scale
        a = np.clip(agent.act(obs), -1, 1)
        np.testing.assert_allclose(a[0], recorded, rtol=0, atol=FLOAT32_POLICY_ATOL)
        obs, *_ = env.step(recorded[None])
    # as in the env's own test: after m agent steps the pose is simulate's sample m * decim
    assert np.array_equal(env.task.batch.st.x[0], out.q_true[m * decim])
    assert np.array_equal(env.task.batch.st.q_meas[0], out.q_meas[m * decim])


def test_residual_is_bounded_by_the_scale() -> None:
    agent, _ = _agent("sac", residual_scale=(0.01, 0.2, 0.05))
    _perturb(agent, 50.0)
    ref = make_reference("star", duration=0.2)
    res = agent_residuals(agent, ref, None, [0])[0]
    scale = np.array([0.01, 0.2, 0.05])
    assert np.all(np.abs(res) <= scale)
    # a residual pushed this hard sits at the bound on most samples
    assert np.mean(np.isclose(np.abs(res), scale, rtol=1e-3)) > 0.5


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_a_few_hundred_steps_train(algo: str) -> None:
    agent, env = _agent(algo)
    before = [p.detach().clone() for p in agent.model.policy.parameters()]
    agent.model.learn(400)
    after = list(agent.model.policy.parameters())
    assert agent.model.num_timesteps >= 400
    assert any(not th.equal(a, b) for a, b in zip(before, after, strict=True))
    obs = env.reset()
    a, _ = agent.model.predict(obs, deterministic=True)
    assert a.shape == (2, 3) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1)
    for lin in actor_mean_layers(agent.model):  # the linear actor stays diagonal in the axes
        w = lin.weight.detach().numpy()
        i, j = np.indices(w.shape)
        assert np.all(w[i % 3 != j % 3] == 0.0) and np.any(w[i % 3 == j % 3] != 0.0)


def test_warmup_takes_zero_residual_and_holds_the_actor() -> None:
    # learning_starts 100 steps of zero action; then 20 critic-only updates (> the run's)
    agent, _ = _agent("sac", hyper={**SHORT, "critic_warmup": 10_000})
    m = agent.model
    critic0 = [p.detach().clone() for p in m.critic.parameters()]
    m.learn(300)
    n_warm = 100 // 2  # vector steps before learning_starts (2 envs)
    assert np.all(m.replay_buffer.actions[:n_warm] == 0.0)
    assert np.any(m.replay_buffer.actions[n_warm:m.replay_buffer.pos] != 0.0)  # exploring
    assert residual_is_zero(m)  # the actor did not move during the critic warm-up
    assert any(not th.equal(a, b) for a, b in zip(critic0, m.critic.parameters(), strict=True))


def test_rate_penalty_is_subtracted() -> None:
    cfg = _cfg("sac")
    settings = resolve_settings(cfg)
    plain = make_training_env(cfg, settings)
    shaped = make_training_env(cfg.replace(rate_penalty=0.5), settings)
    plain.reset()
    shaped.reset()
    rng = np.random.default_rng(1)
    prev = np.zeros((2, 3))
    for _ in range(5):
        a = rng.uniform(-1, 1, (2, 3)).astype(np.float32)
        _, r0, d0, _ = plain.step(a)
        _, r1, _, _ = shaped.step(a)
        want = r0 - 0.5 * np.sum((a.astype(np.float64) - prev) ** 2, axis=1)
        np.testing.assert_allclose(r1, want, rtol=1e-6, atol=1e-6)  # float32 rewards
        prev = a.astype(np.float64)
        prev[d0] = 0.0  # a new episode's rate starts from a zero previous action


def test_save_load_round_trip_and_deterministic_eval(tmp_path: Path) -> None:
    agent, _ = _agent("td3")
    _perturb(agent, 0.5)
    save_agent(tmp_path, agent.model, agent.config, agent.env_settings, agent.layout,
               {"note": 1})
    back = load_agent(tmp_path)
    assert back.config == agent.config and back.record == {"note": 1}
    obs = np.random.default_rng(0).normal(size=(4, agent.layout["obs_dim"])).astype(np.float32)
    assert np.array_equal(back.act(obs), agent.act(obs))
    ref = make_reference("star", duration=0.2)
    a = simulate_agent(back, ref, seed=5)
    b = simulate_agent(back, ref, seed=5)
    assert np.array_equal(a.q_true, b.q_true)
    c = simulate_agent(back, ref, seed=6)
    assert not np.array_equal(a.q_meas, c.q_meas)  # another noise seed is another run


def test_bad_arguments_give_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown algorithm 'a2c'"):
        AgentConfig(algo="a2c")
    with pytest.raises(ValueError, match="timesteps=0"):
        AgentConfig(timesteps=0)
    with pytest.raises(ValueError, match="not found"):
        load_agent(tmp_path / "nope")
    agent, _ = _agent("sac")
    save_agent(tmp_path / "a", agent.model, agent.config, agent.env_settings, agent.layout)
    (tmp_path / "a" / "model.zip").unlink()
    with pytest.raises(ValueError, match="missing model.zip"):
        load_agent(tmp_path / "a")
    # an agent whose observation layout is not the one its config builds
    save_agent(tmp_path / "b", agent.model, agent.config, agent.env_settings, agent.layout)
    doc = json.loads((tmp_path / "b" / "agent.json").read_text())
    doc["config"]["lookahead"] = [3, 10]
    (tmp_path / "b" / "agent.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="another observation layout"):
        load_agent(tmp_path / "b")


def test_cli_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from ztt.cli import main

    for argv, msg in ((["train", "--algo", "a2c", "--out", str(tmp_path / "o")],
                       "--algo: 'a2c' is not allowed"),
                      (["train", "--timesteps", "0", "--out", str(tmp_path / "o")],
                       "--timesteps: 0 is not allowed"),
                      (["eval", "--agent", str(tmp_path / "missing")], "not found")):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and msg in err


def test_eval_cli_rejects_empty_lists_and_bad_speeds(
        capsys: pytest.CaptureFixture[str]) -> None:
    from ztt.cli import main

    for argv, flag in ((["--references", ","], "--references"),
                       (["--references", ""], "--references"),
                       (["--references", "star,,logo"], "--references"),
                       (["--references", "circle"], "--references"),
                       (["--speed", "abc"], "--speed"), (["--speed", ","], "--speed"),
                       (["--speed", "0.5"], "--speed"), (["--speed", "nan"], "--speed")):
        assert main(["eval", "--agent", "default", *argv]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("ztt: error:") and flag in err


def test_a_diverged_or_saturating_checkpoint_is_not_admissible(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The admissibility rule on given run outcomes (RMSE ratios all below 1)."""
    from agents import rollout, validation
    from baselines import BatchResult

    v = object.__new__(validation.Validator)
    v.groups = {g: [object(), object()] for g in validation.GROUPS}
    v.base = {g: np.ones((2, 3)) for g in validation.GROUPS}
    v.base_saturation = {g: np.array([0, 3]) for g in validation.GROUPS}
    v.guarded = ["slow", "fast"]
    n = 2 * len(validation.GROUPS)

    def fake(diverged: list[bool], sat: list[int]):
        def run(agent, refs, params, seeds):
            assert len(refs) == n
            z = np.zeros((n, 3))
            return BatchResult(rmse_measured=z + 0.9, rmse_true=z + 0.9,
                               max_error_measured=z, max_error_true=z, effort_rms=z,
                               effort_max=z, saturation_count=np.array(sat),
                               probe_out_count=np.zeros(n, dtype=np.int64),
                               diverged=np.array(diverged))
        return run

    ok_sat = [0, 3] * len(validation.GROUPS)
    monkeypatch.setattr(rollout, "simulate_agent_batch", fake([False] * n, ok_sat))
    s = v.score(None)
    assert s["admissible"] and s["score"] == pytest.approx(0.9) and s["saturated_more"] == 0
    monkeypatch.setattr(rollout, "simulate_agent_batch",
                        fake([False] * (n - 1) + [True], ok_sat))
    s = v.score(None)
    assert not s["admissible"] and s["diverged"] == 1
    more = list(ok_sat)
    more[2] = 1  # one sample saturated where the base saturated none
    monkeypatch.setattr(rollout, "simulate_agent_batch", fake([False] * n, more))
    s = v.score(None)
    assert not s["admissible"] and s["saturated_more"] == 1 and s["base_saturation"] == 9


def test_a_checkpoint_that_hurts_one_axis_is_not_admissible(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The per-axis guard: Z 1.1 times its base in one guarded group, the other axes 0.5.

    The fast group's mean over the axes is 0.7 and the score 0.567, under the
    limit; the checkpoint is still refused and Z (axis 0) named as the harmed
    axis. A run that diverged on θx alone marks θx only.
    """
    from agents import rollout, validation
    from baselines import BatchResult

    v = object.__new__(validation.Validator)
    v.groups = {g: [object(), object()] for g in validation.GROUPS}
    v.base = {g: np.ones((2, 3)) for g in validation.GROUPS}
    v.base_saturation = {g: np.zeros(2, dtype=np.int64) for g in validation.GROUPS}
    v.guarded = ["slow", "fast"]
    n = 2 * len(validation.GROUPS)

    def fake(rm: np.ndarray):
        def run(agent, refs, params, seeds):
            z = np.zeros((n, 3))
            return BatchResult(rmse_measured=rm, rmse_true=rm, max_error_measured=z,
                               max_error_true=z, effort_rms=z, effort_max=z,
                               saturation_count=np.zeros(n, dtype=np.int64),
                               probe_out_count=np.zeros(n, dtype=np.int64),
                               diverged=np.zeros(n, dtype=bool))
        return run

    rm = np.full((n, 3), 0.5)
    g = list(v.groups).index("fast")
    rm[2 * g:2 * g + 2, 0] = 1.1  # Z on both "fast" curves
    monkeypatch.setattr(rollout, "simulate_agent_batch", fake(rm))
    s = v.score(None)
    assert s["fast"] == pytest.approx(0.7) and s["score"] == pytest.approx((0.5 * 2 + 0.7) / 3)
    assert s["axes"]["fast"] == pytest.approx([1.1, 0.5, 0.5])
    assert s["harmed_axes"] == [0] and not s["admissible"]
    rm3 = np.full((n, 3), 0.5)
    rm3[2 * g, 1] = np.inf  # θx of one "fast" curve
    monkeypatch.setattr(rollout, "simulate_agent_batch", fake(rm3))
    s = v.score(None)
    assert s["axes"]["fast"] == [0.5, float("inf"), 0.5] and s["fast"] == float("inf")
    assert s["harmed_axes"] == [1] and not s["admissible"]
    g = list(v.groups).index("train")  # the same harm in the unguarded training spread
    rm2 = np.full((n, 3), 0.5)
    rm2[2 * g:2 * g + 2, 0] = 1.1
    monkeypatch.setattr(rollout, "simulate_agent_batch", fake(rm2))
    s = v.score(None)
    assert s["harmed_axes"] == [] and s["admissible"]


def test_train_writes_the_best_agent_and_resumes(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    from agents.rl.train import train

    cfg = _cfg("sac", timesteps=400)
    rec = train(cfg, tmp_path, progress=False, log=lambda s: None)
    assert rec["steps"] >= 400 and not rec["interrupted"]
    assert rec["validation"][0]["score"] == 1.0  # the untrained agent is its base
    agent = load_agent(tmp_path)
    r = simulate_agent(agent, _check_reference(agent.record["check"]), seed=0)
    np.testing.assert_array_equal(r.metrics.rmse_true * 1e6, agent.record["check"]["rmse_true"])
    with pytest.raises(ValueError, match="not empty"):
        train(cfg, tmp_path, progress=False, log=lambda s: None)
    _resume_errors_keep_the_history(cfg, tmp_path, rec, monkeypatch, capsys)
    rec2 = train(cfg.replace(timesteps=600), tmp_path, resume=True, progress=False,
                 log=lambda s: None)
    assert rec2["steps"] >= 600
    assert [h["steps"] for h in rec2["validation"]][:len(rec["validation"])] == \
        [h["steps"] for h in rec["validation"]]
    # the resumed env streams are not the run's first ones (cfg.seed), but derived ones
    from agents.rl.runs import resume_seed

    run = json.loads((tmp_path / "run.json").read_text())
    assert run["resumes"] == [{"steps": rec["steps"], "env_seed": resume_seed(0, rec["steps"])}]
    assert resume_seed(0, rec["steps"]) not in (0, resume_seed(0, rec["steps"] + 1))


def _resume_errors_keep_the_history(cfg: AgentConfig, out: Path, rec: dict,
                                    monkeypatch: pytest.MonkeyPatch,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    """A resume that fails (here: the checkpoint cannot load) leaves the run's history."""
    from agents.rl import learners
    from agents.rl.train import train
    from ztt.cli import main

    before = json.loads((out / "run.json").read_text())
    assert before["validation"] and before["best"] is not None

    class _Broken:
        @staticmethod
        def load(*args: object, **kwargs: object) -> None:
            raise KeyboardInterrupt

    monkeypatch.setitem(learners.ALGO_CLASSES, cfg.algo, _Broken)
    with pytest.raises(KeyboardInterrupt):
        train(cfg.replace(timesteps=600), out, resume=True, progress=False, log=lambda s: None)
    monkeypatch.undo()
    after = json.loads((out / "run.json").read_text())
    for key in ("validation", "best", "wall_s", "steps"):
        assert after[key] == before[key], key
    assert [h["steps"] for h in after["validation"]] == [h["steps"] for h in rec["validation"]]
    # an option that differs from the run's is an error, not silently ignored
    with pytest.raises(ValueError, match="n_envs=3 differs"):
        train(cfg.replace(n_envs=3), out, resume=True, progress=False, log=lambda s: None)
    for argv, flag in ((["--seed", "5"], "--seed 5 differs"), (["--n-envs", "4"], "--n-envs 4"),
                       (["--force"], "--resume and --force")):
        assert main(["train", "--resume", "--out", str(out), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("ztt: error:") and flag in err


def _check_reference(check: dict) -> object:
    from ztt_env.protocol import random_references
    from ztt_env.references import SHAPE_OPTIONS

    opts = {**dict(SHAPE_OPTIONS["random"]), **check["reference_options"]}
    return random_references(check["split"], [check["reference_seed"]],
                             duration=check["duration_s"], **opts)[0]


def test_a_residual_at_the_plant_rate_turns_one_controller_into_another() -> None:
    """``benchmarks/residual_rate.py``: with the env's agent acting every sample
    (``control_decimation=1``), the residual ``u_B - u_A`` computed on the live
    measurements makes the run of A the run of B, as ``baselines.simulate`` of B
    gives it (same plant and noise); held over 10 samples, it is not."""
    import importlib.util

    from baselines import make_controller
    from baselines.smc_ndo import SMCNDOGains

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "residual_rate.py"
    spec = importlib.util.spec_from_file_location("residual_rate", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    a = make_controller("smc_ndo")
    g = SMCNDOGains.paper()
    b = make_controller("smc_ndo", gains={**vars(g), "l": 400.0, "a1": 1.0})
    ref = make_reference("star", duration=0.2)
    plant = StageParams().randomize(np.random.default_rng(5))
    want = (simulate(ref, b, plant, seed=4).metrics.rmse_true
            / simulate(ref, a, plant, seed=4).metrics.rmse_true)
    assert not np.allclose(want, 1.0, rtol=1e-2)  # B is another controller on this run
    ratio, _ = mod.run([ref], [plant], [4], a, b, 1, np.full(3, np.inf))
    np.testing.assert_allclose(ratio[0], want, rtol=1e-9)
    held, _ = mod.run([ref], [plant], [4], a, b, 10, np.full(3, np.inf))
    assert not np.allclose(held[0], want, rtol=1e-2)
