"""The env's MDP (observation, reward, flags) derived independently of the task layer.

The plant side is shared: ``simulate()`` runs the same compiled closed loop
as the env, so what these tests check independently is the task layer on top
of it (the observation layout and scaling, the reward formula, the
termination, its penalty and the episode metrics), not the plant.

Each test runs the env with some actions, then runs ``simulate()`` on the
same reference, plant and noise seed with the per-sample residual those
actions stand for (``clip(a, -1, 1) · residual_scale`` held over each agent
step), and rebuilds in a few lines of numpy what the env must have returned:
observation rows, reward, flags, termination penalty, step info and episode
metrics. The constants below are the documented MDP (the table and formulas
of :class:`ztt_env.envs.ZTTStageEnv`), written here on purpose rather than
imported, so that a change to them in the code fails these tests.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines import simulate
from ztt_env.envs import ZTTStageEnv
from ztt_env.references import DEFAULT_AMPLITUDE, make_reference

# the documented MDP (ZTTStageEnv's docstring)
ERR_SCALE = np.array([1e-7, 1e-6, 1e-6])  # [m, rad, rad]
VEL_SCALE = np.array([1e-4, 2e-3, 1e-3])  # [m/s, rad/s, rad/s]
EFFORT_SCALE = 20.0  # [effort units]
TERM_PENALTY = 100.0
VEL_CUTOFF_HZ = 500.0  # the velocity estimate's low-pass (docs/model.md §2.7)
FLAG_PROBE = 2  # probe out of range (ClosedLoopResult.flags)
# a slow, small star: every base controller tracks it inside its default bound
REF = make_reference("star", duration=0.3, lead_in=0.05, dwell=0.02,
                     amplitude=0.1 * DEFAULT_AMPLITUDE)


def _run_env(env: ZTTStageEnv, actions: np.ndarray, seed: int = 0) -> dict:
    """Reset with ``seed``, step ``actions`` (stopping at the end); collect the outputs."""
    obs0, _ = env.reset(seed=seed)
    out = {"obs": [obs0], "reward": [], "term": [], "trunc": [], "info": []}
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        for key, v in (("obs", obs), ("reward", r), ("term", term), ("trunc", trunc),
                       ("info", info)):
            out[key].append(v)
        if term or trunc:
            break
    out["obs"] = np.array(out["obs"])
    out["noise_seed"] = int(env.task.noise_seed[0])
    return out


def _simulate(env: ZTTStageEnv, ref, actions: np.ndarray, noise_seed: int,
              guard: float = 1e-2):
    """``simulate()`` of the same episode with the per-sample residual of ``actions``."""
    d = env.config.control_decimation
    clipped = np.clip(actions, -1.0, 1.0)
    res = np.repeat(clipped * np.asarray(env.config.residual_scale), d, axis=0)
    series = np.zeros((ref.n_steps, 3))
    m = min(len(res), ref.n_steps)
    series[:m] = res[:m]
    ctrl = env.task.controller
    return simulate(ref, ctrl, env.config.params, seed=noise_seed, residual=series,
                    guard=guard), series, clipped


def _velocity_estimate(q_meas: np.ndarray, dt: float) -> np.ndarray:
    """Backward difference of the measured pose through the first-order low-pass."""
    a = 1.0 - np.exp(-2.0 * np.pi * VEL_CUTOFF_HZ * dt)
    w = np.zeros_like(q_meas)
    for k in range(1, len(q_meas)):
        w[k] = w[k - 1] + a * ((q_meas[k] - q_meas[k - 1]) / dt - w[k - 1])
    return w


def _expected_obs(sim, series: np.ndarray, clipped: np.ndarray, ref, d: int, has_ndo: bool,
                  lookahead: tuple[int, int]) -> np.ndarray:
    """Observation rows after each agent step (and at the reset), from the simulate() run."""
    n_la, spacing = lookahead
    vel = _velocity_estimate(sim.q_meas, ref.dt)
    rows = []
    for t in range(len(clipped) + 1):
        k = t * d  # plant sample the observation is taken at
        e = (sim.q_meas[k] - ref.pos[k]) / ERR_SCALE
        v = vel[k] / VEL_SCALE
        if k == 0:  # nothing applied yet: controller state zero
            u_base = np.zeros(3)
            dhat = np.zeros(3)
            prev = np.zeros(3)
        else:  # the base effort and NDO estimate of the last sample, the last action
            u_base = sim.effort[k - 1] - series[k - 1]
            dhat = sim.d_hat[k - 1]
            prev = clipped[t - 1]
        la = [(ref.pos[min(k + j * spacing * d, ref.n_steps - 1)] - ref.pos[k])
              / DEFAULT_AMPLITUDE for j in range(1, n_la + 1)]
        # one layout for every base: the NDO slot holds 0 (simulate's d_hat) without an NDO
        assert has_ndo or not np.any(dhat)
        parts = [e, v, u_base / EFFORT_SCALE, dhat / EFFORT_SCALE]
        rows.append(np.concatenate(parts + la + [prev]))
    return np.array(rows)


@pytest.mark.parametrize("base", ["pid", "smc", "smc_ndo", "none"])
def test_observation_rows_layout_and_scaling(base: str) -> None:
    env = ZTTStageEnv(reference=REF, base_controller=base, residual_scale=(0.2, 3.0, 1.0),
                      lookahead=(3, 4))
    actions = np.random.default_rng(1).uniform(-1.5, 1.5, (80, 3))  # some beyond the bound
    got = _run_env(env, actions, seed=2)
    assert not any(got["term"]), "the reference is meant to be tracked inside the bound"
    sim, series, clipped = _simulate(env, REF, actions, got["noise_seed"])
    want = _expected_obs(sim, series, clipped, REF, 10, base == "smc_ndo", (3, 4))
    assert got["obs"].shape == want.shape == (81, 3 * (4 + 3 + 1))  # the same for every base
    assert got["obs"].dtype == np.float32
    # float32 observations: 6e-8 relative resolution; the tiny atol is for entries that are 0
    np.testing.assert_allclose(got["obs"], want, rtol=1e-6, atol=1e-6)


def _window_mean_sq(err: np.ndarray, d: int, n_steps: int, stop: int | None = None
                    ) -> np.ndarray:
    """Per agent step, mean over its window of the squared error (n_steps, 3).

    ``stop``: the sample after which the run stopped (its window is cut there).
    """
    out = np.zeros((n_steps, 3))
    for t in range(n_steps):
        hi = (t + 1) * d if stop is None else min((t + 1) * d, stop + 1)
        out[t] = np.mean(err[t * d:hi] ** 2, axis=0)
    return out


@pytest.mark.parametrize(("weights", "penalty", "pose"),
                         [((1.0, 1.0, 1.0), 1e-3, "true"), ((1.0, 2.0, 0.5), 0.05, "true"),
                          ((0.0, 1.0, 3.0), 0.0, "measured")])
def test_reward_and_step_info(weights: tuple, penalty: float, pose: str) -> None:
    kw = {} if weights == (1.0, 1.0, 1.0) else {"reward_weights": weights}
    if penalty != 1e-3:
        kw["action_penalty"] = penalty
    env = ZTTStageEnv(reference=REF, base_controller="smc_ndo", reward_pose=pose,
                      residual_scale=(0.1, 2.0, 0.2), **kw)
    actions = np.random.default_rng(3).uniform(-1.2, 1.2, (60, 3))
    got = _run_env(env, actions, seed=4)
    assert len(got["reward"]) == 60 and not any(got["term"])
    sim, _, clipped = _simulate(env, REF, actions, got["noise_seed"])
    d = 10
    ms_true = _window_mean_sq(sim.error_true, d, 60)
    ms_meas = _window_mean_sq(sim.error_measured, d, 60)
    w = np.asarray(weights) / np.sum(weights)
    e2 = ms_true if pose == "true" else ms_meas
    want = -(e2 / ERR_SCALE**2) @ w - penalty * np.sum(clipped**2, axis=1)
    np.testing.assert_allclose(got["reward"], want, rtol=1e-9)
    info_true = np.array([i["error_true_rms_m_rad"] for i in got["info"]])
    info_meas = np.array([i["error_measured_rms_m_rad"] for i in got["info"]])
    np.testing.assert_allclose(info_true, np.sqrt(ms_true), rtol=1e-9)
    np.testing.assert_allclose(info_meas, np.sqrt(ms_meas), rtol=1e-9)


def test_termination_its_penalty_and_the_early_end() -> None:
    """Residual pushes θx beyond a tight bound: terminated on the step of the first excess.

    The compiled loop checks the pose after each sample against that
    sample's reference and stops there, so the terminating window's reward
    averages its samples up to and including that one.
    """
    bound = 3e-6
    env = ZTTStageEnv(reference=REF, base_controller="smc_ndo", residual_scale=(0.0, 20.0, 0.0),
                      error_bound=bound)
    actions = np.tile([0.0, 1.0, 0.0], (100, 1))
    got = _run_env(env, actions, seed=5)
    sim, _, clipped = _simulate(env, REF, actions, got["noise_seed"])
    excess = np.max(np.abs(sim.q_true[1:] - REF.pos[:-1]), axis=1) > bound
    k_stop = int(np.argmax(excess))
    assert excess[k_stop]
    d = 10
    t_term = k_stop // d
    assert len(got["term"]) == t_term + 1 and got["term"][-1] and not got["trunc"][-1]
    assert not any(got["term"][:-1]) and not any(got["trunc"])
    e2 = _window_mean_sq(sim.error_true, d, t_term + 1, stop=k_stop)
    want = -(e2 / ERR_SCALE**2) @ np.full(3, 1 / 3) - 1e-3 * np.sum(clipped[:t_term + 1]**2,
                                                                      axis=1)
    want[-1] -= TERM_PENALTY
    np.testing.assert_allclose(got["reward"], want, rtol=1e-9)
    m = got["info"][-1]["episode_metrics"]
    assert m["terminated"] and m["return"] == pytest.approx(np.sum(want), rel=1e-12)
    if k_stop < REF.metric_start:  # in the lead-in: no RMSE
        assert m["ended_early"] and m["n_samples"] == 0


def test_probe_out_of_range_terminates() -> None:
    """No base controller, a full positive Z action: the probes leave their range."""
    env = ZTTStageEnv(reference=REF, base_controller="none", residual_scale=(100.0, 0.0, 0.0))
    actions = np.tile([1.0, 0.0, 0.0], (100, 1))
    got = _run_env(env, actions, seed=6)
    sim, _, _ = _simulate(env, REF, actions, got["noise_seed"])
    assert not sim.diverged  # the error bound is not what ends it
    k_out = int(np.argmax(sim.flags & FLAG_PROBE))
    assert sim.flags[k_out] & FLAG_PROBE
    assert len(got["term"]) == k_out // 10 + 1 and got["term"][-1]
    assert got["reward"][-1] < -TERM_PENALTY


def test_truncation_and_episode_metrics() -> None:
    """Run to the end: truncated on the step that reaches the last sample; RMSE over the path.

    The decimation 37 divides the 3700 transitions of the reference but not
    its 700-sample lead-in and dwell, so one window straddles the path's
    start: agent steps whose window begins on the path proper enter the
    episode's metrics.
    """
    d = 37
    assert (REF.n_steps - 1) % d == 0 and REF.metric_start % d != 0
    env = ZTTStageEnv(reference=REF, base_controller="smc", control_decimation=d,
                      residual_scale=(0.1, 2.0, 0.5))
    n_agent = (REF.n_steps - 1) // d
    actions = np.random.default_rng(7).uniform(-1, 1, (n_agent + 5, 3))
    got = _run_env(env, actions, seed=8)
    assert len(got["trunc"]) == n_agent and got["trunc"][-1] and not any(got["trunc"][:-1])
    assert not any(got["term"])
    sim, _, _ = _simulate(env, REF, actions[:n_agent], got["noise_seed"])
    first = int(np.ceil(REF.metric_start / d)) * d  # first window start on the path
    last = n_agent * d  # the samples run: 0 .. last - 1
    m = got["info"][-1]["episode_metrics"]
    assert m["n_samples"] == last - first
    assert not m["terminated"] and not m["ended_early"] and m["path_fraction"] < 1.0
    assert m["units"] == {"Z": "um", "theta_x": "urad", "theta_y": "urad"}
    for key, err in (("rmse_true_um_urad", sim.error_true),
                     ("rmse_measured_um_urad", sim.error_measured)):
        want = np.sqrt(np.mean(err[first:last] ** 2, axis=0)) * 1e6
        np.testing.assert_allclose(list(m[key].values()), want, rtol=1e-9)
    assert m["return"] == pytest.approx(float(np.sum(got["reward"])), rel=1e-12)
