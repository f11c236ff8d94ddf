"""What the residual learner starts from and learns with: the least-squares
feed-forward initialisation, the asymmetric actor-critic and the reward
relative to the base controller."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
th = pytest.importorskip("torch")

from agents.config import AgentConfig  # noqa: E402
from agents.env_settings import resolve_settings  # noqa: E402
from agents.layout import env_layout  # noqa: E402
from agents.rl.agent import ResidualAgent  # noqa: E402
from agents.rl.features import feature_index  # noqa: E402
from agents.rl.feedforward import (  # noqa: E402
    FeedforwardFit,
    _Curves,
    _InLoop,
    fit_feedforward,
    load_feedforward,
    lookahead_features,
    observation_inputs,
)
from agents.rl.learners import build_for_config  # noqa: E402
from agents.rl.policies import SelectFeatures  # noqa: E402
from agents.rl.training_env import make_training_env  # noqa: E402
from agents.rl.vec_env import native_env  # noqa: E402
from agents.rollout import agent_residuals  # noqa: E402
from ztt_env.envs import ZTTStageVectorEnv  # noqa: E402
from ztt_env.references import make_reference  # noqa: E402

SHORT = {"learning_starts": 100, "critic_warmup": 20, "buffer_size": 5000, "batch_size": 64}


def _cfg(algo: str = "sac", **kw) -> AgentConfig:
    base = {"algo": algo, "n_envs": 2, "timesteps": 300, "episode_duration": 0.3,
            "val_curves": 1, "reward_weights": (1.0, 1.0, 1.0), "control_decimation": 10,
            "hyper": {"n_steps": 64, "batch_size": 64, "n_epochs": 1} if algo == "ppo"
            else SHORT}
    base.update(kw)
    return AgentConfig(**base)


def test_lookahead_features_are_the_env_observation() -> None:
    """The fit's features (numpy, from the reference) are what the compiled env observes."""
    ref = make_reference("star", duration=0.3)
    env = ZTTStageVectorEnv(1, reference=ref, base_controller="smc_ndo", lookahead=(5, 10),
                            control_decimation=10)
    obs, _ = env.reset(seed=0)
    feats = lookahead_features(ref, (5, 10), 10)
    cols = np.arange(12, 27)  # SMC-NDO: error, velocity, effort, NDO (12), then 5 x 3
    for j in range(60):
        want = feats[10 * j].T.reshape(-1)  # (3 axes, 5 samples) -> sample-major, axis-minor
        np.testing.assert_allclose(obs[0, cols], want, rtol=2e-7, atol=1e-9)
        obs, *_ = env.step(np.zeros((1, 3), dtype=np.float32))
    # held over each agent step
    assert np.array_equal(feats[10 * 7], feats[10 * 7 + 9])


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_loaded_feedforward_is_the_agents_residual(algo: str) -> None:
    """After loading, the agent applies ``scale · squash(F · W)`` per axis, nothing else."""
    cfg = _cfg(algo)
    fit = FeedforwardFit(weights=np.array([[0.3, -0.2, 0.5, 0.1, -0.4],
                                           [-0.6, 0.2, 0.1, 0.3, 0.2],
                                           [0.9, -0.5, 0.4, -0.1, 0.7]]) * 8.0,
                         scale=np.array([0.7, 30.0, 3.0]),
                         squash="clip" if algo == "ppo" else "tanh", peak=np.zeros(3))
    settings = resolve_settings(cfg.replace(residual_scale=tuple(fit.scale)))
    env = make_training_env(cfg, settings)
    lay = env_layout(native_env(env))
    model = build_for_config(cfg, env, lay)
    load_feedforward(model, fit, lay, cfg.features)
    agent = ResidualAgent(model, cfg, settings, lay)
    ref = make_reference("star", duration=0.3)
    got = agent_residuals(agent, ref, None, 0)[0]
    z = np.einsum("tkm,km->tk", lookahead_features(ref, cfg.lookahead, cfg.control_decimation),
                  fit.weights)
    squashed = np.clip(z, -1, 1) if algo == "ppo" else np.tanh(z)
    assert np.mean(np.abs(z) > 1) > 0.05  # the test reaches the squash's nonlinear part
    np.testing.assert_allclose(got, fit.scale * squashed, rtol=0, atol=2e-6 * fit.scale.max())


def test_fit_generalises_to_validation_curves() -> None:
    """Fitted on 4 training curves, the feed-forward lowers SMC-NDO's error on unseen ones.

    The validation curves are of the validation split (other seeds, one per
    speed band), on the nominal plant; what a linear filter of the reference
    lookahead can remove is the base's tracking lag (docs/agents.md). A
    regression that only fitted its training noise would not carry over to
    other curves. The runs are deterministic (fixed seeds), so the bound is not
    a statistical tolerance: over three sets of validation seeds this fit gave
    mean ratios of 0.64-0.71; 0.8 leaves room for another CPU's rounding and
    fails for a fit that removes less than a fifth of the error.
    """
    from baselines import simulate
    from ztt_env.protocol import random_references, reference_seeds

    cfg = AgentConfig(episode_duration=1.0, features="reference", curves="bands",
                      control_decimation=10)
    fit = fit_feedforward(cfg, n_curves=4, iters=1)
    assert np.all(np.asarray(fit.ratio[-1]) < 1.0)  # the training objective went down
    refs = random_references("validation", reference_seeds("validation", 4, seed=1),
                             duration=1.0)
    ctrl = cfg.controller()
    ratios = []
    for ref in refs:
        z = np.einsum("tkm,km->tk", lookahead_features(ref, cfg.lookahead,
                                                      cfg.control_decimation), fit.weights)
        base = simulate(ref, ctrl, seed=3).metrics.rmse_true
        ff = simulate(ref, ctrl, seed=3, residual=fit.scale * np.tanh(z)).metrics.rmse_true
        ratios.append(ff / base)
    ratios = np.array(ratios)
    assert np.mean(ratios) < 0.8, ratios
    assert np.all(ratios.mean(axis=0) < 1.0), ratios  # every axis, on average


def _probe_layout(cfg: AgentConfig) -> dict:
    """The layout of ``cfg``'s env, read from a compiled env (not from the config)."""
    env = ZTTStageVectorEnv(1, base_controller=cfg.controller(), reference="random",
                            episode_duration=0.1, lookahead=cfg.lookahead,
                            control_decimation=cfg.control_decimation)
    lay = env_layout(env)
    env.close()
    return lay


def test_in_loop_runs_on_the_lookahead_equal_the_open_loop_ones() -> None:
    """The in-loop runner (the compiled vector env, a numpy policy per sub-env, the
    residual replayed through ``simulate``) gives, for weights on the lookahead only,
    the errors of the open-loop path (numpy features of the reference + ``simulate``)."""
    cfg = AgentConfig(episode_duration=0.4, control_decimation=10)
    curves = _Curves(cfg, 3, 0)
    lay = _probe_layout(cfg)
    scale = np.array([0.99, 63.0, 2.55])
    loop = _InLoop(cfg, curves, scale, "tanh", lay)
    w = np.array([[9.0, -3.0, 1.0, 2.0, -1.0], [5.0, -2.0, 0.0, 1.0, 1.0],
                  [7.0, 1.0, -2.0, 0.5, 0.3]])
    theta = np.zeros(3 * loop.n_in)
    for k in range(3):  # the last 5 inputs of each axis are its lookahead samples
        theta[(k + 1) * loop.n_in - 5:(k + 1) * loop.n_in] = w[k]
    errs, _ = loop.errors([theta])
    moved = 0.0
    for i, f in enumerate(curves.feats):
        want = curves.error(i, scale * np.tanh(np.einsum("tkm,km->tk", f, w)))
        np.testing.assert_allclose(errs[0][i], want, rtol=0, atol=1e-9 * np.abs(want).max())
        moved = max(moved, float(np.abs(want - curves.base[i]).max() / np.abs(want).max()))
    assert moved > 0.01  # the residual changed the run
    # a destabilising velocity feedback (+5 per unit input, pre-squash) makes the env end
    # some runs at its safety bound: those count as diverged, not as the base's error
    theta[[1, loop.n_in + 1, 2 * loop.n_in + 1]] = 5.0
    errs, _ = loop.errors([theta])
    finite = [bool(np.all(np.isfinite(e))) for e in errs[0]]
    assert not all(finite)
    assert all(np.all(np.isinf(e)) for e, f in zip(errs[0], finite, strict=True) if not f)


def test_in_loop_fit_feeds_back_and_carries_over_to_validation_curves() -> None:
    """``features="all"``: fitted in the loop on one training curve per band (the
    moves included, 7 curves), the linear policy weighs the feedback entries,
    lowers its training objective, and loaded into SAC's actor lowers SMC-NDO's
    error on 7 unseen validation curves, one per band. The runs are deterministic
    (fixed seeds), so the bound is not a statistical tolerance: with validation
    seed 1 (used here) the mean ratio is 0.82 (axes 0.79, 0.80, 0.86); 0.95 fails
    a fit that removes less than a twentieth.
    """
    from agents.rollout import simulate_agent
    from baselines import simulate
    from ztt_env.protocol import BANDS_WITH_MOVES, band_references, reference_seeds

    cfg = _cfg(episode_duration=1.0, features="all")
    n = len(BANDS_WITH_MOVES)  # one curve per band
    fit = fit_feedforward(cfg, n_curves=n, iters=1)
    lay = _probe_layout(cfg)
    assert fit.inputs == observation_inputs(lay)
    assert np.mean(np.asarray(fit.ratio[-1]) ** 2) < 1.0
    back = FeedforwardFit.from_dict(fit.to_dict())
    assert back.inputs == fit.inputs and np.array_equal(back.weights, fit.weights)
    settings = resolve_settings(cfg.replace(residual_scale=tuple(fit.scale)))
    env = make_training_env(cfg, settings)
    model = build_for_config(cfg, env, lay)
    load_feedforward(model, fit, lay, cfg.features)
    agent = ResidualAgent(model, cfg, settings, lay)
    obs = np.random.default_rng(0).normal(size=(7, lay["obs_dim"])).astype(np.float32)
    w = np.zeros((3, lay["obs_dim"]))
    for k in range(3):
        w[k, fit.inputs[k]] = fit.weights[k]
    np.testing.assert_allclose(agent.act(obs), np.tanh(obs.astype(float) @ w.T), atol=2e-6)
    refs = band_references("validation", reference_seeds("validation", n, seed=1),
                           duration=1.0, bands=BANDS_WITH_MOVES)
    ctrl = cfg.controller()
    base = [simulate(r, ctrl, seed=3).metrics.rmse_true for r in refs]
    ratios = np.array([simulate_agent(agent, r, seed=3).metrics.rmse_true / b
                       for r, b in zip(refs, base, strict=True)])
    assert np.mean(ratios) < 0.95, ratios
    assert np.all(ratios.mean(axis=0) < 1.0), ratios
    # the fed-back entries (error, velocity, base effort, NDO) carry part of the gain
    fit.weights[:, :4] = 0.0
    load_feedforward(model, fit, lay, cfg.features)
    ff_only = np.array([simulate_agent(agent, r, seed=3).metrics.rmse_true / b
                        for r, b in zip(refs, base, strict=True)])
    assert np.mean(ff_only) > np.mean(ratios) + 0.02, (ff_only, ratios)
    ref_model = build_for_config(cfg.replace(features="reference"), env, lay)
    with pytest.raises(ValueError, match="does not see"):
        load_feedforward(ref_model, fit, lay, "reference")
    with pytest.raises(ValueError, match="another layout"):
        load_feedforward(model, FeedforwardFit.from_dict({**fit.to_dict(), "inputs": [
            [j + 1 for j in ins] for ins in fit.inputs]}), lay, "all")


def test_default_bound_is_three_times_the_cancelling_effort() -> None:
    """The documented bound of a fitted SMC-NDO agent: 3 x (0.33, 21, 0.85) effort units
    (the cancelling effort), the same from the fit, from ``resolve_settings`` and for
    ``ztt train``; from a zero residual, the env's exploration-safe default, a tenth of it."""
    cfg = AgentConfig(episode_duration=0.5, control_decimation=10)
    fit = fit_feedforward(cfg, n_curves=2, iters=0)
    np.testing.assert_allclose(fit.scale, [0.99, 63.0, 2.55])
    np.testing.assert_allclose(resolve_settings(cfg)["residual_scale"], [0.99, 63.0, 2.55])
    np.testing.assert_allclose(resolve_settings(cfg.replace(init="zero"))["residual_scale"],
                               [0.033, 2.1, 0.085])
    given = fit_feedforward(cfg, scale=(1.0, 2.0, 3.0), n_curves=2, iters=0)
    np.testing.assert_array_equal(given.scale, [1.0, 2.0, 3.0])


def test_curves_are_training_curves() -> None:
    from ztt_env.protocol import TRAIN_REFERENCE_SEEDS

    c = _Curves(AgentConfig(episode_duration=0.2, control_decimation=10), 3, seed=0)
    assert all(r.info["seed"] in TRAIN_REFERENCE_SEEDS for r in c.refs)


def test_actor_sees_the_reference_only_and_the_critic_everything() -> None:
    cfg = _cfg("sac", features="reference")
    settings = resolve_settings(cfg)
    env = make_training_env(cfg, settings)
    lay = env_layout(native_env(env))
    model = build_for_config(cfg, env, lay)
    assert model.observation_space.shape == (lay["obs_dim"],)
    ext = model.actor.features_extractor
    assert isinstance(ext, SelectFeatures)
    np.testing.assert_array_equal(ext._index.numpy(), feature_index(lay, "reference"))
    first = next(m for m in model.critic.qf0 if isinstance(m, th.nn.Linear))
    assert first.in_features == lay["obs_dim"] + 3
    # the actor ignores the error entries; the critic does not
    g = th.Generator().manual_seed(0)
    with th.no_grad():
        for p in model.actor.parameters():
            p.copy_(th.randn(p.shape, generator=g))
        obs = th.randn(4, lay["obs_dim"], generator=g)
        moved = obs.clone()
        moved[:, :3] += 5.0
        a = model.actor(obs, deterministic=True)
        assert th.equal(a, model.actor(moved, deterministic=True))
        assert not th.equal(model.critic(obs, a)[0], model.critic(moved, a)[0])


def test_bad_init_and_views_give_one_line_errors(tmp_path) -> None:
    from agents.rl.train import train

    with pytest.raises(ValueError, match="init='nope'"):
        AgentConfig(init="nope")
    with pytest.raises(ValueError, match="PPO's critic sees what its actor sees"):
        AgentConfig(algo="ppo", features="reference", critic_features="all")
    with pytest.raises(ValueError, match="allowed pairs"):
        AgentConfig(features="all", critic_features="reference")
    with pytest.raises(ValueError, match="at least 1 lookahead sample"):
        fit_feedforward(AgentConfig(lookahead=(0, 10)), n_curves=1)
    with pytest.raises(ValueError, match=r"scale=\(1.0, -2.0, 3.0\) must be finite and >= 0"):
        fit_feedforward(AgentConfig(), scale=(1.0, -2.0, 3.0), n_curves=1)
    with pytest.raises(ValueError, match="needs a linear actor"):
        train(_cfg("sac", hyper={**SHORT, "actor_net": [8]}), tmp_path, progress=False,
              log=lambda s: None)
    # records from before the fields: a zero actor whose critic saw what the actor saw
    old = AgentConfig(features="reference").to_dict()
    del old["init"], old["critic_features"], old["features"]
    del old["relative_reward"], old["curves"]
    back = AgentConfig.from_dict(old)
    assert back.init == "zero" and back.critic_view == "reference"
    assert back.features == "reference"
    assert back.relative_reward is False and back.curves == "single"


def test_relative_reward_is_zero_for_the_zero_residual() -> None:
    """With a zero residual the agent's run is the base's (``baselines.simulate`` of the
    same curve, plant and noise), so the relative reward is 0 up to float32 rounding;
    with a residual it is the plain reward minus the same base reward."""
    cfg = AgentConfig(n_envs=3, episode_duration=0.2, control_decimation=10)
    settings = resolve_settings(cfg)
    rel = make_training_env(cfg, settings)
    plain = make_training_env(cfg.replace(relative_reward=False), settings)
    zero_env = make_training_env(cfg.replace(relative_reward=False), settings)
    for e in (rel, plain, zero_env):
        e.reset()
    zero = np.zeros((3, 3), dtype=np.float32)
    biggest, worst, ends = 0.0, 0.0, 0
    for _ in range(2200):  # more than two episodes of 900 agent steps each
        _, r, d, _ = rel.step(zero)
        _, r0, d0, _ = plain.step(zero)
        zero_env.step(zero)
        assert np.array_equal(d, d0)
        biggest, worst = max(biggest, float(np.max(np.abs(r0)))), max(worst,
                                                                        float(np.max(np.abs(r))))
        ends += int(d.sum())
    assert ends >= 6  # new episodes (new curves, plants and noise) were followed
    assert biggest > 1.0
    assert worst <= 1e-6 * biggest  # float32 rounding of the env's reward
    # with a residual: the plain reward minus the base's, which the third env (the same
    # streams and episodes, the zero residual) earns on the same step
    a = np.full((3, 3), 0.02, dtype=np.float32)  # small enough not to end an episode
    for _ in range(50):
        _, r, d, _ = rel.step(a)
        _, r0, _, _ = plain.step(a)
        _, rz, dz, _ = zero_env.step(zero)
        assert not d.any() and not dz.any()  # the three envs stay in the same episodes
        np.testing.assert_allclose(r, r0 - rz, rtol=1e-5, atol=1e-5 * np.max(np.abs(rz)))


def test_warmup_takes_the_fitted_action_then_the_actor_rate_applies() -> None:
    """After the fit, the warm-up replays the fitted policy's action (not zero, not uniform),
    and once the critic-only updates are over the actor learns at ``actor_learning_rate``."""
    from agents.hyper import default_hyper

    hyper = {**default_hyper("sac", 2, "lstsq"), **SHORT, "critic_warmup": 5}
    cfg = _cfg("sac", hyper=hyper)
    fit = FeedforwardFit(weights=np.full((3, 5), 4.0), scale=np.array([0.99, 63.0, 2.55]),
                         squash="tanh", peak=np.zeros(3))
    settings = resolve_settings(cfg)
    env = make_training_env(cfg, settings)
    lay = env_layout(native_env(env))
    model = build_for_config(cfg, env, lay)
    load_feedforward(model, fit, lay, cfg.features)
    model.learn(300)
    n_warm = 100 // 2  # vector steps before learning_starts (2 envs)
    taken = model.replay_buffer.actions[:n_warm].reshape(-1, 3)
    assert np.any(taken != 0.0)
    obs = model.replay_buffer.observations[:n_warm].reshape(-1, lay["obs_dim"])
    want, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(taken, want, atol=0.05)  # the actor moved only after the warm-up
    assert model._n_updates > 5
    assert model.actor.optimizer.param_groups[0]["lr"] == pytest.approx(1e-5)
    assert model.critic.optimizer.param_groups[0]["lr"] == pytest.approx(3e-4)


def test_an_interrupted_fit_is_loaded_again_on_resume(tmp_path, monkeypatch) -> None:
    """Ctrl-C between the untrained checkpoint and the fitted one: ``--resume`` loads the
    recorded fit into the actor before RL (its validation equals an uninterrupted run's),
    instead of learning from the zero actor."""
    from agents import validation
    from agents.rl.train import train

    cfg = _cfg("sac", timesteps=200, val_every=200,
               hyper={**SHORT, "init_curves": 2, "init_iters": 0})
    straight = train(cfg, tmp_path / "straight", progress=False, log=lambda s: None)
    calls = {"n": 0}
    real = validation.Validator.score

    def score(self, agent):
        calls["n"] += 1
        if calls["n"] == 2:  # the fitted agent's validation
            raise KeyboardInterrupt
        return real(self, agent)

    monkeypatch.setattr(validation.Validator, "score", score)
    out = tmp_path / "resumed"
    first = train(cfg, out, progress=False, log=lambda s: None)
    assert first["interrupted"] and [h["stage"] for h in first["validation"]] == ["untrained"]
    monkeypatch.setattr(validation.Validator, "score", real)
    rec = train(None, out, resume=True, progress=False, log=lambda s: None)
    assert [h["stage"] for h in rec["validation"]][:2] == ["untrained", "feedforward"]
    want = straight["validation"][1]
    got = rec["validation"][1]
    assert want["stage"] == "feedforward" and want["score"] != 1.0
    assert got["score"] == want["score"]  # the same fitted actor
    assert rec["feedforward"] == straight["feedforward"] | {"wall_s": rec["feedforward"]["wall_s"]}


def test_a_fit_refused_on_one_axis_is_validated_with_that_axis_off(tmp_path,
                                                                   monkeypatch) -> None:
    """Validation refuses the fit on Z alone: the next checkpoint is the fit with Z's
    weights at zero, whose Z residual is exactly 0 while θx's and θy's are not; a
    Ctrl-C before that checkpoint is resumed into it."""
    from agents import validation
    from agents.rl.train import MASKED_STAGE, train
    from agents.rollout import agent_residuals

    cfg = _cfg("sac", timesteps=200, val_every=200,
               hyper={**SHORT, "init_curves": 2, "init_iters": 0})
    real = validation.Validator.score
    calls = {"n": 0}
    seen: list[np.ndarray] = []

    def score(self, agent):
        calls["n"] += 1
        s = real(self, agent)
        if calls["n"] == 2:  # the fit: say it hurt Z
            return {**s, "harmed_axes": [0], "admissible": False}
        if calls["n"] == 3:
            raise KeyboardInterrupt
        if calls["n"] == 4:  # the masked fit, after --resume
            seen.append(agent_residuals(agent, self.groups["fast"][0])[0])
        return s

    monkeypatch.setattr(validation.Validator, "score", score)
    out = tmp_path / "run"
    first = train(cfg, out, progress=False, log=lambda s: None)
    assert first["interrupted"]
    assert [h["stage"] for h in first["validation"]] == ["untrained", "feedforward"]
    rec = train(None, out, resume=True, progress=False, log=lambda s: None)
    stages = [h["stage"] for h in rec["validation"]]
    assert stages[:3] == ["untrained", "feedforward", MASKED_STAGE]
    assert stages.count(MASKED_STAGE) == 1 and rec["validation"][2]["masked_axes"] == [0]
    (res,) = seen
    assert np.all(res[:, 0] == 0.0)  # Z: the base alone
    assert np.all(np.any(res[:, 1:] != 0.0, axis=0))  # θx, θy: the fit's residual


def test_more_bad_input_gives_one_line_errors(tmp_path, monkeypatch) -> None:
    from agents.rl import feedforward
    from agents.rl.train import train

    with pytest.raises(ValueError, match="init_curves=0 must be an integer >= 1"):
        train(_cfg("sac", hyper={**SHORT, "init_curves": 0}), tmp_path / "a", progress=False,
              log=lambda s: None)
    with pytest.raises(ValueError, match="scale=.* must be a float or 3 per-axis floats"):
        fit_feedforward(AgentConfig(), scale=(1.0, 2.0), n_curves=1)
    # a fit made through tanh does not go into PPO's clipped actor
    cfg = _cfg("ppo")
    settings = resolve_settings(cfg)
    env = make_training_env(cfg, settings)
    lay = env_layout(native_env(env))
    fit = FeedforwardFit(weights=np.zeros((3, 5)), scale=np.ones(3), squash="tanh",
                         peak=np.zeros(3))
    with pytest.raises(ValueError, match="made through 'tanh'.*'clip'"):
        load_feedforward(build_for_config(cfg, env, lay), fit, lay, cfg.features)
    # a base that diverges on a training curve: no fit, and a line that says so
    monkeypatch.setattr(feedforward._Curves, "error",
                        lambda self, i, residual: np.full((10, 3), np.inf))
    with pytest.raises(ValueError, match="base controller diverged on training curve 0"):
        fit_feedforward(AgentConfig(episode_duration=0.2), n_curves=1)


def test_a_run_recorded_before_the_new_options_resumes(tmp_path) -> None:
    """A ``run.json`` without ``init``, ``critic_features``, ``relative_reward``, ``curves``
    or the new hyperparameters (the previous format) resumes with their old meaning."""
    import json

    from agents.rl.train import train

    old_hyper = {k: v for k, v in SHORT.items()}
    cfg = _cfg("sac", timesteps=200, val_every=200, init="zero", features="reference",
               critic_features="reference",
               relative_reward=False, curves="single", hyper=old_hyper)
    train(cfg, tmp_path, progress=False, log=lambda s: None)
    path = tmp_path / "run.json"
    run = json.loads(path.read_text())
    for key in ("init", "critic_features", "relative_reward", "curves"):
        del run["config"][key]
    for key in ("init_curves", "init_iters", "actor_learning_rate"):
        run["config"]["hyper"].pop(key, None)
    path.write_text(json.dumps(run))
    rec = train(AgentConfig.from_dict(run["config"]).replace(timesteps=400), tmp_path,
                resume=True, progress=False, log=lambda s: None)
    assert rec["steps"] >= 400 and not rec["interrupted"]


def test_ctrl_c_before_the_first_checkpoint_exits_130(tmp_path, monkeypatch, capsys) -> None:
    from agents import validation
    from ztt.cli import main

    def interrupted(self, agent):
        raise KeyboardInterrupt

    monkeypatch.setattr(validation.Validator, "score", interrupted)
    code = main(["train", "--algo", "sac", "--init", "zero", "--n-envs", "2", "--timesteps", "200",
                 "--control-decimation", "10", "--no-progress", "--out", str(tmp_path / "run")])
    assert code == 130
    assert "nothing in" in capsys.readouterr().err
