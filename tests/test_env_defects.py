"""Four env defects a first training run found, each pinned by a test.

1. the native vector env reused a bank of 16 curves forever (no fresh curve
   per episode, curve seeds outside the training split);
2. an episode that ended in the lead-in reported an RMSE of 0 (and PID's
   episodes did so on the default random curve);
3. one residual scale (0.5 effort units) for every base controller;
4. SI step info beside µm/µrad episode metrics under the same kind of name.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines import make_controller, simulate
from ztt_env import RandomizationSpec
from ztt_env.envs import ZTTStageEnv, ZTTStageVectorEnv
from ztt_env.envs.defaults import EXPLORATION_FRACTION, default_cancel_effort
from ztt_env.metrics import DISPLAY_UNITS
from ztt_env.params import nominal_model
from ztt_env.protocol import (
    TRAIN_REFERENCE_SEEDS,
    VALIDATION_REFERENCE_SEEDS,
    random_references,
    reference_seeds,
)

# a short random curve and a coarse agent step keep every episode a few steps long
SHORT = {"episode_duration": 0.05, "control_decimation": 200}
BASES = ("pid", "smc", "smc_ndo")


def _current_curve(task, i: int) -> np.ndarray:
    """The reference positions member ``i`` of a task is following now (n_steps, 3)."""
    return np.array(task.reference(i).pos)


def _episode_curves(venv: ZTTStageVectorEnv, n_episodes: int) -> list[list[np.ndarray]]:
    """Step ``venv`` with zero actions until each sub-env has begun ``n_episodes`` episodes."""
    n = venv.num_envs
    curves: list[list[np.ndarray]] = [[_current_curve(venv.task, i)] for i in range(n)]
    zero = np.zeros((n, 3))
    pending = np.zeros(n, dtype=bool)
    while min(len(c) for c in curves) < n_episodes:
        _, _, term, trunc, _ = venv.step(zero)
        for i in np.flatnonzero(pending):  # these sub-envs were reset on this step
            curves[i].append(_current_curve(venv.task, int(i)))
        pending = term | trunc
    return curves


def test_every_episode_of_every_sub_env_draws_a_fresh_curve() -> None:
    n, n_ep = 3, 8  # 24 episodes: more than the old 16-curve bank could hold
    venv = ZTTStageVectorEnv(n, **SHORT)
    venv.reset(seed=0)
    curves = [c for per_env in _episode_curves(venv, n_ep) for c in per_env]
    assert len(curves) >= n * n_ep
    distinct = {c.tobytes() for c in curves}
    assert len(distinct) == len(curves)  # no curve is ever reused


def test_curve_seeds_come_from_the_training_split_by_default() -> None:
    venv = ZTTStageVectorEnv(4, **SHORT)
    venv.reset(seed=0)
    for _ in range(30):
        venv.step(np.zeros((4, 3)))
    for i in range(4):
        assert venv.task.reference(i).info["seed"] in TRAIN_REFERENCE_SEEDS
    env = ZTTStageEnv(reference_split="validation", **SHORT)
    for s in range(5):
        env.reset(seed=s)
        assert env.task.reference(0).info["seed"] in VALIDATION_REFERENCE_SEEDS


def test_vector_env_on_random_curves_equals_single_envs_across_resets() -> None:
    """Sub-env i of the native env is the single env seeded ``seed + i``, episode after episode.

    The single env draws each curve from its own generator, so equality also
    shows the vector env's curves come from each sub-env's own stream (the old
    bank was drawn from sub-env 0's stream).
    """
    n = 3
    venv = ZTTStageVectorEnv(n, **SHORT)
    singles = [ZTTStageEnv(**SHORT) for _ in range(n)]
    ov, _ = venv.reset(seed=20)
    os_ = np.stack([e.reset(seed=20 + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(ov, os_)
    rng = np.random.default_rng(0)
    pending = np.zeros(n, dtype=bool)
    n_resets = 0
    for _ in range(120):  # three 38-step episodes or more per sub-env
        a = rng.uniform(-1, 1, (n, 3))
        ov, rv, tv, uv, _ = venv.step(a)
        rows = []
        for i, e in enumerate(singles):
            if pending[i]:  # the vector env's next-step reset
                rows.append((e.reset()[0], 0.0, False, False))
                n_resets += 1
            else:
                o, r, t, u, _ = e.step(a[i])
                rows.append((o, r, t, u))
        assert np.array_equal(ov, np.stack([r[0] for r in rows]))
        assert np.array_equal(rv, np.array([r[1] for r in rows]))
        assert np.array_equal(tv, np.array([r[2] for r in rows]))
        assert np.array_equal(uv, np.array([r[3] for r in rows]))
        pending = tv | uv
    assert n_resets >= 2 * n


def test_an_episode_ended_in_the_lead_in_reports_no_rmse() -> None:
    env = ZTTStageEnv(base_controller="pid", error_bound=1e-7)  # PID leaves 0.1 µm at once
    env.reset(seed=0)
    term = trunc = False
    while not (term or trunc):
        _, _, term, trunc, info = env.step(np.zeros(3))
    assert term and not trunc
    m = info["episode_metrics"]
    assert m["n_samples"] == 0 and m["terminated"] and m["ended_early"]
    assert m["path_fraction"] == 0.0
    for key in ("rmse_true_um_urad", "rmse_measured_um_urad"):
        assert all(np.isnan(v) for v in m[key].values())


@pytest.mark.parametrize("base", BASES)
def test_default_bound_lets_every_base_reach_the_path(base: str) -> None:
    """20 held-out (validation) curves per base: none terminates, all cover the whole path."""
    env = ZTTStageEnv(base_controller=base, reference_split="validation")
    zero = np.zeros(3)
    for s in range(20):
        env.reset(seed=s)
        term = trunc = False
        while not (term or trunc):
            _, _, term, trunc, info = env.step(zero)
        m = info["episode_metrics"]
        assert not m["terminated"] and not m["ended_early"], (base, s)
        assert m["path_fraction"] == 1.0 and m["n_samples"] > 0


@pytest.mark.parametrize("base", BASES)
def test_cancelling_effort_matches_the_bases_own_error(base: str) -> None:
    """The cancelling effort covers the base's error on most held-out curves, not oversized.

    The cancelling effort ``m ë + c ė + k e`` of the base's true error (nominal
    model, docs/env.md) is computed here from ``simulate()`` runs on 20
    validation curves. The default was set at the 95th percentile of its
    per-curve peak on training curves, so on 20 other curves about 1 per axis
    exceeds it (binomial, mean 1, σ ≈ 1): more than 6 (5σ) means the default
    does not cover the base's error; a median peak below a quarter of the
    scale means it is far larger than the error it is meant to cancel.
    """
    scale = np.asarray(default_cancel_effort(base))
    np.testing.assert_allclose(ZTTStageEnv(base_controller=base).config.residual_scale,
                               EXPLORATION_FRACTION * scale, rtol=0.05)  # 2 digits
    model = nominal_model()
    m, c, k = (np.asarray(x) for x in (model.m, model.c, model.k))
    peaks = []
    for ref in random_references("validation", reference_seeds("validation", 20, seed=1)):
        e = simulate(ref, make_controller(base), seed=0).error_true
        ed = np.gradient(e, ref.dt, axis=0)
        corr = m * np.gradient(ed, ref.dt, axis=0) + c * ed + k * e
        peaks.append(np.max(np.abs(corr[ref.metric_start:]), axis=0))
    peaks = np.array(peaks)
    assert np.all(np.sum(peaks > scale, axis=0) <= 6), (base, scale, peaks.max(0))
    assert np.all(np.median(peaks, axis=0) >= scale / 4), (base, scale, np.median(peaks, 0))


@pytest.mark.parametrize("base", BASES)
def test_initial_exploration_ends_no_episode_early(base: str) -> None:
    """Random full-range actions, as an SB3 learner starts (``clip(N(0, 1), -1, 1)`` per
    step and axis), on 16 randomised plants for one default episode: the env's default
    ``residual_scale`` and ``error_bound`` let every member reach the end of its curve."""
    env = ZTTStageVectorEnv(16, base_controller=base, randomize=RandomizationSpec())
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    ended = np.zeros(16, dtype=bool)
    while not ended.all():
        a = np.clip(rng.normal(0.0, 1.0, (16, 3)), -1.0, 1.0)
        _, _, term, trunc, _ = env.step(a)
        assert not np.any(term & ~ended), (base, np.flatnonzero(term & ~ended))
        ended |= trunc
    env.close()


def test_units_are_named_in_the_keys() -> None:
    env = ZTTStageEnv(**SHORT)
    env.reset(seed=0)
    term = trunc = False
    sq, n = np.zeros(3), 0
    while not (term or trunc):
        _, _, term, trunc, info = env.step(np.zeros(3))
        assert set(info) >= {"error_true_rms_m_rad", "error_measured_rms_m_rad"}
        assert "error_true_rms" not in info
        sq += info["error_true_rms_m_rad"] ** 2
        n += 1
    m = info["episode_metrics"]
    assert m["units"] == DISPLAY_UNITS and "rmse_true" not in m
    # the step errors are SI (m, rad), the episode's are µm / µrad: same order, ×1e6
    assert all(1e-12 < v < 1e-3 for v in info["error_true_rms_m_rad"])
    assert all(1e-6 < v < 1e3 for v in m["rmse_true_um_urad"].values())


def test_vector_env_takes_one_curve_option_set_per_member() -> None:
    """A list of ``reference_options``: member i draws every episode with item i mod n;
    a dict (the usual case) gives the very curves it gave before."""
    from ztt_env.protocol import SPEED_BANDS

    opts = [b.options() for b in SPEED_BANDS]
    n = len(opts) + 2  # more members than option sets: items wrap around
    env = ZTTStageVectorEnv(n, reference_options=opts, episode_duration=0.2)
    env.reset(seed=3)
    for _ in range(2):  # the first episode, then one after a reset of every member
        for i in range(n):
            got = env.task.reference(i).info["options"]
            band = SPEED_BANDS[i % len(SPEED_BANDS)]
            assert (got["min_freq"], got["max_freq"]) == (band.min_freq, band.max_freq)
        env.reset_members(np.ones(n, dtype=bool))
    one = ZTTStageVectorEnv(2, reference_options=dict(opts[1]), episode_duration=0.2)
    listed = ZTTStageVectorEnv(2, reference_options=[dict(opts[1])], episode_duration=0.2)
    one.reset(seed=5)
    listed.reset(seed=5)
    for i in range(2):
        np.testing.assert_array_equal(one.task.reference(i).pos, listed.task.reference(i).pos)
    with pytest.raises(ValueError, match="needs the vector env"):
        ZTTStageEnv(reference_options=opts)
    with pytest.raises(ValueError, match="non-empty list of such dicts"):
        ZTTStageVectorEnv(2, reference_options=[])
    with pytest.raises(ValueError, match="may not set 'seed'"):
        ZTTStageVectorEnv(2, reference_options=[{}, {"seed": 1}])
