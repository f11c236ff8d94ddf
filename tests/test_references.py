"""Tests of ztt_env.references: shapes, derivatives, range, options and errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ztt_env.paper import paper_results
from ztt_env.params import StageParams
from ztt_env.references import (
    DEFAULT_AMPLITUDE,
    DEFAULT_DURATION,
    EVALUATION_NAMES,
    REFERENCE_NAMES,
    SHAPE_OPTIONS,
    Reference,
    check_in_range,
    chirp_signal,
    from_array,
    from_csv,
    load_reference,
    make_reference,
    probe_margin,
)

AMPLITUDE_SHAPES = ("star", "logo", "spiral", "sine", "random")


@pytest.fixture(scope="module")
def defaults() -> dict[str, Reference]:
    return {name: make_reference(name, seed=0) for name in REFERENCE_NAMES}


def paper_amplitude() -> np.ndarray:
    """Per-axis half motion of the paper's spiral: max error / (error % of motion) / 2."""
    d = paper_results()["max_tracking_error_smcndo"]
    err = np.array([d["spiral"]["Z_nm"], d["spiral"]["theta_x_nrad"],
                    d["spiral"]["theta_y_nrad"]]) * 1e-9
    pct = np.array([d["spiral_error_pct_of_motion"][k] for k in ("Z", "theta_x", "theta_y")])
    return 0.5 * err / (pct / 100.0)


def rel_err(approx: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """Max |approx - exact| per axis over interior samples, relative to max |exact|."""
    scale = np.max(np.abs(exact), axis=0)
    scale = np.where(scale > 0.0, scale, 1.0)
    return np.max(np.abs(approx - exact)[1:-1], axis=0) / scale


# ------------------------------------------------------------------- basics
def test_names_and_constants(defaults: dict[str, Reference]) -> None:
    # every listed name builds, and the evaluation shapes are the paper's Table 3 ones
    assert all(defaults[name].name == name for name in REFERENCE_NAMES)
    assert set(EVALUATION_NAMES) == set(paper_results()["table3_rmse"]) <= set(REFERENCE_NAMES)
    assert set(SHAPE_OPTIONS) == set(REFERENCE_NAMES) == set(DEFAULT_DURATION)
    # the default amplitude is the paper's motion (see test_probe_range_with_paper_amplitudes)
    assert DEFAULT_AMPLITUDE.shape == (3,) and np.all(DEFAULT_AMPLITUDE > 0)
    with pytest.raises(TypeError):
        SHAPE_OPTIONS["star"]["n_loops"] = 2  # type: ignore[index]
    with pytest.raises(ValueError):
        DEFAULT_AMPLITUDE[0] = 1.0


@pytest.mark.parametrize("name", REFERENCE_NAMES)
def test_shapes_dtypes_and_info(defaults: dict[str, Reference], name: str) -> None:
    ref = defaults[name]
    n = ref.n_steps
    assert ref.name == name
    assert ref.dt == 1e-4
    for arr in (ref.pos, ref.vel, ref.acc):
        assert arr.shape == (n, 3)
        assert arr.dtype == np.float64
        assert np.all(np.isfinite(arr))
        assert not arr.flags.writeable
    assert ref.t.shape == (n,)
    assert ref.t[0] == 0.0
    assert ref.duration == pytest.approx((n - 1) * ref.dt)
    info = ref.info
    assert ref.duration == pytest.approx(info["lead_in"] + info["dwell"] + info["duration"])
    json.dumps(info)  # JSON-serialisable
    assert info["name"] == name
    assert set(info["options"]) == set(SHAPE_OPTIONS[name])


def test_default_durations(defaults: dict[str, Reference]) -> None:
    """The path proper lasts the documented default, or what the options imply."""
    got = {name: ref.info["duration"] for name, ref in defaults.items()}
    for name in ("star", "logo", "spiral", "random"):
        assert got[name] == pytest.approx(DEFAULT_DURATION[name])
        assert defaults[name].n_steps == pytest.approx(  # samples = lead-in + dwell + path
            round((0.5 + 0.2 + DEFAULT_DURATION[name]) / 1e-4) + 1, abs=1)
    sine, stair, chirp = (SHAPE_OPTIONS[n] for n in ("sine", "staircase", "chirp"))
    assert got["sine"] == pytest.approx(sine["n_cycles"] / sine["frequency"])
    levels = 2 * stair["n_steps"] + 1  # up n_steps, down n_steps
    assert got["staircase"] == pytest.approx(levels * stair["hold"]
                                             + (levels - 1) * stair["transition"])
    # one sweep per actuator, at rest in between
    assert got["chirp"] == pytest.approx(3 * DEFAULT_DURATION["chirp"] + 2 * chirp["rest"])
    assert make_reference("star", duration=3.0).info["duration"] == pytest.approx(3.0)


# -------------------------------------------------------------- derivatives
DERIVATIVE_CASES = [
    ("star", {}, 1e-3),
    ("logo", {}, 1e-3),
    ("spiral", {}, 1e-3),
    ("sine", {}, 1e-3),
    ("random", {}, 1e-3),
    # 5 ms steps and a 250 Hz sweep need a finer grid for a 2nd-order difference.
    ("staircase", {"dt": 1e-5, "hold": 0.02, "n_steps": 2}, 1e-2),
    ("chirp", {"dt": 1e-5, "duration": 1.0, "actuator": 1, "taper": 0.1}, 1e-3),
]


@pytest.mark.parametrize(("name", "kwargs", "tol"), DERIVATIVE_CASES)
def test_derivatives_match_gradient(defaults: dict[str, Reference], name: str, kwargs: dict,
                                    tol: float) -> None:
    ref = make_reference(name, **kwargs) if kwargs else defaults[name]
    grad_v = np.gradient(ref.pos, ref.dt, axis=0)
    grad_a = np.gradient(ref.vel, ref.dt, axis=0)
    assert np.all(rel_err(grad_v, ref.vel) < tol / 10)
    assert np.all(rel_err(grad_a, ref.acc) < tol)


def test_chirp_default_grid_derivatives(defaults: dict[str, Reference]) -> None:
    # At 10 kHz the central difference of a 250 Hz sine is off by (ω dt)²/6 ≈ 0.4 %.
    ref = defaults["chirp"]
    assert np.all(rel_err(np.gradient(ref.vel, ref.dt, axis=0), ref.acc) < 6e-3)


@pytest.mark.parametrize("name", REFERENCE_NAMES)
def test_starts_at_origin_at_rest_and_ends_at_rest(defaults: dict[str, Reference],
                                                   name: str) -> None:
    ref = defaults[name]
    np.testing.assert_array_equal(ref.pos[0], 0.0)
    np.testing.assert_array_equal(ref.vel[0], 0.0)
    np.testing.assert_array_equal(ref.acc[0], 0.0)
    vmax = np.max(np.abs(ref.vel), axis=0)
    amax = np.max(np.abs(ref.acc), axis=0)
    assert np.all(np.abs(ref.vel[-1]) <= 1e-9 * vmax)
    assert np.all(np.abs(ref.acc[-1]) <= 1e-9 * amax)


@pytest.mark.parametrize("name", REFERENCE_NAMES)
def test_metric_start_after_lead_in_and_dwell(defaults: dict[str, Reference], name: str) -> None:
    ref = defaults[name]
    assert ref.metric_start == 7000
    assert ref.t[ref.metric_start] == pytest.approx(0.7)
    dwell = slice(5000, 7001)
    np.testing.assert_array_equal(ref.pos[dwell], np.broadcast_to(ref.pos[7000], (2001, 3)))
    np.testing.assert_array_equal(ref.vel[dwell], 0.0)
    np.testing.assert_array_equal(ref.acc[dwell], 0.0)
    # The path proper moves soon after the dwell (the staircase first holds level 0).
    later = ref.metric_start + (6000 if name == "staircase" else 200)
    assert np.any(ref.pos[later] != ref.pos[ref.metric_start])


def test_custom_lead_in_and_dwell() -> None:
    ref = make_reference("spiral", duration=2.0, lead_in=0.3, dwell=0.0)
    assert ref.metric_start == 3000
    assert ref.info["lead_in"] == pytest.approx(0.3)
    assert ref.info["dwell"] == 0.0
    np.testing.assert_allclose(ref.pos[3000], [-12e-6, 0.0, 0.0], atol=1e-18)
    # Lead-in is a quintic: half way at half time, at rest at both ends.
    np.testing.assert_allclose(ref.pos[1500], 0.5 * ref.pos[3000], rtol=1e-12, atol=1e-20)
    with pytest.raises(ValueError, match="lead_in=0.0 s is shorter than one sample"):
        make_reference("spiral", duration=2.0, lead_in=0.0)
    # A shape that starts at the origin needs no lead-in.
    assert make_reference("sine", lead_in=0.0, dwell=0.0).metric_start == 0


# -------------------------------------------------------------- probe range
@pytest.mark.parametrize("name", REFERENCE_NAMES)
def test_probe_range_with_defaults(defaults: dict[str, Reference], name: str) -> None:
    ref = defaults[name]
    params = StageParams()
    gaps = params.gap0 + ref.pos @ params.probe_geometry.T
    assert gaps.min() > 1e-6
    assert gaps.max() < params.probe_range - 1e-6
    margin = probe_margin(ref, params)
    assert margin == pytest.approx(min(gaps.min(), params.probe_range - gaps.max()))
    assert check_in_range(ref) == margin


@pytest.mark.parametrize("name", REFERENCE_NAMES)
def test_probe_range_with_paper_amplitudes(name: str) -> None:
    amp = paper_amplitude()
    np.testing.assert_allclose(amp, DEFAULT_AMPLITUDE, rtol=0.02)
    kwargs = {"staircase": {}, "sine": {"frequency": 0.5}}.get(name, {"duration": 2.0})
    ref = make_reference(name, amplitude=amp, seed=1, **kwargs)
    assert probe_margin(ref) > 1e-6
    if name in AMPLITUDE_SHAPES:
        assert np.all(np.max(np.abs(ref.pos), axis=0) <= amp * (1 + 1e-9))


def test_out_of_range_raises_and_margin_negative() -> None:
    with pytest.raises(ValueError, match=r"reference 'spiral' drives probe \d out of its range"):
        make_reference("spiral", amplitude=[30e-6, 370e-6, 220e-6], duration=1.0)
    pos = np.array([[0.0, 0.0, 0.0], [30e-6, 0.0, 0.0]])
    assert probe_margin(pos) == pytest.approx(-5e-6)
    with pytest.raises(ValueError, match=r"gap 55\.000 µm"):
        check_in_range(pos)


# --------------------------------------------------------------- amplitudes
@pytest.mark.parametrize("name", AMPLITUDE_SHAPES)
def test_amplitude_respected(defaults: dict[str, Reference], name: str) -> None:
    amp = DEFAULT_AMPLITUDE * (0.8 if name == "sine" else 1.0)
    peak = np.max(np.abs(defaults[name].pos), axis=0)
    assert np.all(peak <= amp * (1 + 1e-9))
    assert defaults[name].info["amplitude"] == pytest.approx(amp.tolist())
    custom = np.array([5e-6, 100e-6, 150e-6])
    kwargs = {"frequency": 0.5} if name == "sine" else {"duration": 2.0}
    peak = np.max(np.abs(make_reference(name, amplitude=custom, seed=2, **kwargs).pos), axis=0)
    assert np.all(peak <= custom * (1 + 1e-9))


def test_peaks_reach_amplitude(defaults: dict[str, Reference]) -> None:
    peak = {n: np.max(np.abs(defaults[n].pos), axis=0) for n in AMPLITUDE_SHAPES}
    np.testing.assert_allclose(peak["star"], DEFAULT_AMPLITUDE, rtol=1e-9)
    np.testing.assert_allclose(peak["logo"][1:], DEFAULT_AMPLITUDE[1:], rtol=1e-9)
    lift = SHAPE_OPTIONS["logo"]["lift"]  # the pen-up Z lift, a fraction of amp_Z
    np.testing.assert_allclose(peak["logo"][0], lift * DEFAULT_AMPLITUDE[0], rtol=1e-6)
    np.testing.assert_allclose(peak["spiral"][[0, 2]], DEFAULT_AMPLITUDE[[0, 2]], rtol=1e-9)
    np.testing.assert_allclose(peak["sine"], 0.8 * DEFAULT_AMPLITUDE, rtol=1e-6)


@pytest.mark.parametrize("name", ["star", "logo", "spiral", "sine", "random", "staircase"])
def test_acceleration_bounded_and_continuous(defaults: dict[str, Reference], name: str) -> None:
    ref = defaults[name]
    acc = ref.acc
    amax = np.max(np.abs(acc), axis=0)
    jump = np.max(np.abs(np.diff(acc, axis=0)), axis=0)
    limit = 0.25 if name == "staircase" else 0.01  # 5 ms steps span only 50 samples
    assert np.all(jump <= limit * amax)
    if name != "staircase":  # the slow shapes stay far below 1 g-equivalent per metre
        assert np.all(amax < 1e3 * DEFAULT_AMPLITUDE)


# ------------------------------------------------------------ shape details
def test_star_geometry(defaults: dict[str, Reference]) -> None:
    ref = defaults["star"]
    p = ref.pos[ref.metric_start:]
    x, y = p[:, 1] / DEFAULT_AMPLITUDE[1], p[:, 2] / DEFAULT_AMPLITUDE[2]
    r = np.hypot(x, y)
    z = p[:, 0] / DEFAULT_AMPLITUDE[0]
    # Outer points carry Z = +amp, inner ones Z = -amp; rounded corners pull the radius in.
    assert r[z > 0.999].min() > 0.85
    assert r[z < -0.999].max() < 0.5
    assert r.min() > 0.3
    # Closed loop: ends where it started.
    np.testing.assert_allclose(p[-1], p[0], atol=1e-12 * DEFAULT_AMPLITUDE.max())
    two = make_reference("star", n_loops=2, duration=4.0)
    assert np.sum(np.diff(np.sign(two.pos[two.metric_start:, 0])) > 0) == 10


def test_logo_lift_only_between_strokes(defaults: dict[str, Reference]) -> None:
    ref = defaults["logo"]
    z = ref.pos[ref.metric_start:, 0]
    lifted = z > 1e-3 * DEFAULT_AMPLITUDE[0]
    n_moves = np.sum(np.diff(lifted.astype(int)) == 1)
    assert n_moves == ref.info["n_strokes"] - 1 == 3
    assert z.min() == 0.0  # pen-down strokes at Z = 0
    flat = make_reference("logo", lift=0.0, duration=8.0)
    np.testing.assert_array_equal(flat.pos[:, 0], 0.0)
    # Writing direction is theta_y: the word runs from -amp_y to +amp_y.
    p = ref.pos[ref.metric_start:]
    assert p[0, 2] == pytest.approx(-DEFAULT_AMPLITUDE[2])
    assert p[-1, 2] == pytest.approx(DEFAULT_AMPLITUDE[2])


def test_spiral_geometry(defaults: dict[str, Reference]) -> None:
    ref = defaults["spiral"]
    p = ref.pos[ref.metric_start:] / DEFAULT_AMPLITUDE
    np.testing.assert_allclose(p[0], [-1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p[-1], [1.0, 0.0, 1.0], atol=1e-12)
    r = np.hypot(p[:, 1], p[:, 2])
    np.testing.assert_allclose(r, (p[:, 0] + 1.0) / 2.0, atol=1e-12)  # r linear in Z
    angle = np.unwrap(np.arctan2(p[:, 1], p[:, 2])[1:])
    assert (angle[-1] - angle[0]) / (2 * np.pi) == pytest.approx(3.0, abs=1e-3)
    assert np.all(np.diff(p[:, 0]) >= 0.0)


def test_staircase_steps_exact(defaults: dict[str, Reference]) -> None:
    ref = defaults["staircase"]
    size = paper_results()["staircase_resolution_test"]["step_size"]  # the paper's steps
    step = np.array([size["Z_nm"], size["theta_nrad"], size["theta_nrad"]]) * 1e-9
    opt = SHAPE_OPTIONS["staircase"]
    n_up = opt["n_steps"]
    levels = np.array(ref.info["levels"])
    assert levels.shape == (2 * n_up + 1, 3)
    np.testing.assert_allclose(np.abs(np.diff(levels, axis=0)),
                               np.broadcast_to(step, (2 * n_up, 3)), rtol=1e-12)
    np.testing.assert_allclose(levels[n_up], n_up * step, rtol=1e-15)
    plateaus = ref.info["plateaus"]
    assert len(plateaus) == 2 * n_up + 1
    hold = round(opt["hold"] / ref.dt)
    for (k0, k1), level in zip(plateaus, levels, strict=True):
        assert k1 - k0 == hold - int(opt["settle"] * hold)  # the settled part of each hold
        assert k0 >= ref.metric_start
        np.testing.assert_array_equal(ref.pos[k0:k1], np.broadcast_to(level, (k1 - k0, 3)))
        np.testing.assert_array_equal(ref.vel[k0:k1], 0.0)
    means = np.array([ref.pos[k0:k1].mean(axis=0) for k0, k1 in plateaus])
    np.testing.assert_allclose(np.abs(np.diff(means, axis=0)),
                               np.broadcast_to(step, (2 * n_up, 3)), rtol=1e-9)
    # Amplitude is ignored; options change the steps.
    small = make_reference("staircase", step=(10e-9, 1e-7, 2e-7), n_steps=2, hold=0.1,
                           amplitude=[1e-6, 1e-5, 1e-5])
    assert np.array(small.info["levels"]).shape == (5, 3)
    assert small.info["amplitude"] is None
    np.testing.assert_allclose(np.max(small.pos, axis=0), [20e-9, 2e-7, 4e-7], rtol=1e-12)
    assert small.info["duration"] == pytest.approx(5 * 0.1 + 4 * 5e-3)


def test_sine_whole_cycles(defaults: dict[str, Reference]) -> None:
    ref = defaults["sine"]
    p = ref.pos[ref.metric_start:]
    np.testing.assert_array_equal(ref.pos[:ref.metric_start], 0.0)  # trivial lead-in
    assert np.all(np.abs(p[-1]) < 1e-12)
    for j in range(3):
        crossings = np.flatnonzero(np.diff(np.sign(p[1:-1, j])) != 0)
        assert len(crossings) == 3  # two whole cycles: zero crossings at 1/2, 1, 3/2
    assert ref.info["duration"] == pytest.approx(40.0)
    fast = make_reference("sine", frequency=0.5, n_cycles=3)
    assert fast.info["duration"] == pytest.approx(6.0)
    by_duration = make_reference("sine", duration=10.0)
    assert by_duration.info["options"]["frequency"] == pytest.approx(0.2)
    with pytest.raises(ValueError, match="duration=10.0 s contradicts"):
        make_reference("sine", duration=10.0, frequency=0.5)


def test_chirp_signal_frequency_span() -> None:
    sig = chirp_signal(10.0, 1.0, 250.0, 1e-4)
    assert sig.shape == (100000,)
    assert sig[0] == 0.0
    assert sig[1] > 0.0
    assert np.max(np.abs(sig)) <= 1.0
    t = np.arange(sig.size) * 1e-4
    # Zero crossings are half periods apart: instantaneous frequency 1 / (2 Δt).
    idx = np.flatnonzero(np.diff(np.signbit(sig)))[1:]
    tz = t[idx] - sig[idx] / ((sig[idx + 1] - sig[idx]) / 1e-4)
    f_est = 0.5 / np.diff(tz)
    f_true = 1.0 + 249.0 * (0.5 * (tz[1:] + tz[:-1])) / 10.0
    np.testing.assert_allclose(f_est, f_true, rtol=2e-3)
    # A line through the estimates sweeps 1 Hz at t = 0 to 250 Hz at t = 10 s.
    slope, start = np.polyfit(0.5 * (tz[1:] + tz[:-1]), f_est, 1)
    assert start == pytest.approx(1.0, abs=0.05)
    assert start + 10.0 * slope == pytest.approx(250.0, rel=1e-3)
    assert f_est.max() == pytest.approx(250.0, rel=0.01)


def test_chirp_one_actuator_at_a_time(defaults: dict[str, Reference]) -> None:
    ref = defaults["chirp"]
    jinv = np.asarray(StageParams().jinv)
    delta = ref.pos @ jinv.T  # actuator displacement [m]
    segs = ref.info["segments"]
    assert [s["actuator"] for s in segs] == [0, 1, 2]
    assert segs[0]["start"] == ref.metric_start
    assert segs[-1]["stop"] == ref.n_steps - 1
    taper = int(0.2 / ref.dt)
    for seg in segs:
        k0, k1, i = seg["start"], seg["stop"], seg["actuator"]
        assert k1 - k0 == 100000
        others = [j for j in range(3) if j != i]
        assert np.max(np.abs(delta[k0:k1, others])) < 1e-12 * 1e-6
        expected = 1e-6 * chirp_signal(10.0, 1.0, 250.0, ref.dt)
        np.testing.assert_allclose(delta[k0 + taper:k1 - taper, i],
                                   expected[taper:-taper], atol=1e-15)
        assert np.max(np.abs(delta[k0:k1, i])) == pytest.approx(1e-6, rel=1e-4)
    single = make_reference("chirp", actuator=2, duration=1.0, f1=50.0, stroke=2e-6)
    assert [s["actuator"] for s in single.info["segments"]] == [2]
    assert single.info["amplitude"] is None
    assert np.max(np.abs(single.pos @ jinv.T)[:, 2]) == pytest.approx(2e-6, rel=1e-3)


def test_random_determinism_and_bounds() -> None:
    a = make_reference("random", seed=7)
    b = make_reference("random", seed=7)
    c = make_reference("random", seed=8)
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.acc, b.acc)
    assert not np.allclose(a.pos, c.pos)
    assert a.info["seed"] == 7
    freqs = np.array(a.info["frequencies_hz"])
    assert freqs.shape == (3, 3)
    assert np.all((freqs >= 0.05) & (freqs <= 2.0))
    peak = np.max(np.abs(a.pos), axis=0)
    np.testing.assert_allclose(peak, DEFAULT_AMPLITUDE * np.array(a.info["scale"]), rtol=1e-9)
    assert np.all(peak <= DEFAULT_AMPLITUDE * (1 + 1e-9))
    slow = make_reference("random", seed=7, max_freq=0.2, n_components=2)
    assert np.max(np.array(slow.info["frequencies_hz"])) <= 0.2
    fresh = make_reference("random")
    again = make_reference("random", seed=fresh.info["seed"])
    np.testing.assert_array_equal(fresh.pos, again.pos)


def test_random_moves_rest_to_rest() -> None:
    """``kind="moves"``: whole quintic moves no shorter than 1/max_freq, rests of up to
    twice each move (half the time at rest on average), ending at rest; its analytic
    velocity and acceleration integrate to its position and velocity."""
    opts = {"kind": "moves", "min_freq": 2.0, "max_freq": 200.0, "duration": 2.0}
    a = make_reference("random", seed=7, **opts)
    np.testing.assert_array_equal(a.pos, make_reference("random", seed=7, **opts).pos)
    assert not np.allclose(a.pos, make_reference("random", seed=7, duration=2.0).pos)
    assert a.info["kind"] == "moves" and min(a.info["n_moves"]) >= 2
    peak = np.max(np.abs(a.pos), axis=0)
    np.testing.assert_allclose(peak, DEFAULT_AMPLITUDE * np.array(a.info["scale"]), rtol=1e-9)
    dt = a.dt
    # trapezoidal integrals of the analytic derivatives; the rule's error is of order
    # (dt / T)² = 4e-4 on the shortest move (T = 5 ms, 50 samples), a wrong derivative O(1)
    for x, dx in ((a.pos, a.vel), (a.vel, a.acc)):
        integral = np.concatenate([np.zeros((1, 3)),
                                   np.cumsum(0.5 * (dx[1:] + dx[:-1]) * dt, axis=0)])
        assert np.all(np.abs(x - x[0] - integral) <= 2e-3 * np.max(np.abs(x), axis=0))
    for seed in (5, 7):  # seed 5 draws a move of under 6 ms
        r = make_reference("random", seed=seed, **opts)
        assert np.all(r.vel[-1] == 0.0) and np.all(r.acc[-1] == 0.0)
        path = slice(r.metric_start, r.n_steps)
        runs = []
        for k in range(3):
            moving = np.abs(r.vel[path, k]) > 1e-9 * np.max(np.abs(r.vel[:, k]))
            # rests are uniform in [0, 2] moves: a rest fraction of 1/2 on average
            # (0.33-0.66 over 120 axes of seeds 0-39)
            assert 0.2 < 1.0 - moving.mean() < 0.8
            edges = np.flatnonzero(np.diff(moving.astype(int)))
            runs += list(np.diff(edges)[(1 if moving[0] else 0)::2] * dt)  # whole moves [s]
        assert len(runs) >= 5 and min(runs) >= 1.0 / 200.0 - 2 * dt
    with pytest.raises(ValueError, match="kind"):
        make_reference("random", seed=7, kind="steps")


# -------------------------------------------------------- user trajectories
def smooth_user_curve(t: np.ndarray) -> np.ndarray:
    """Curve at rest, with zero acceleration, at t = 0 and t = 2 s, [m, rad, rad]."""
    s = np.sin(0.5 * np.pi * t)
    return np.column_stack([8e-6 * s**4, 200e-6 * s**4 * np.cos(np.pi * t),
                            -100e-6 * s**6])


def test_from_array_resamples_with_spline() -> None:
    t = np.linspace(0.0, 2.0, 2001)
    pos = smooth_user_curve(t)
    ref = from_array(pos, t=t, name="demo")
    assert ref.name == "demo"
    assert ref.metric_start == 7000
    assert ref.n_steps == 7000 + 20001
    path = ref.pos[ref.metric_start:]
    np.testing.assert_allclose(path, smooth_user_curve(np.arange(20001) * 1e-4),
                               atol=1e-9 * 100e-6)
    grad_a = np.gradient(ref.vel, ref.dt, axis=0)
    assert np.all(rel_err(grad_a, ref.acc) < 1e-4)
    assert np.all(rel_err(np.gradient(ref.pos, ref.dt, axis=0), ref.vel) < 1e-5)
    np.testing.assert_allclose(ref.vel[-1], 0.0, atol=1e-20)  # clamped: at rest at the end
    by_dt = from_array(pos, dt=1e-3, name="demo")
    np.testing.assert_allclose(by_dt.pos, ref.pos, rtol=0, atol=1e-18)
    assert json.dumps(ref.info)


def test_csv_round_trip(tmp_path) -> None:
    t = np.linspace(0.0, 2.0, 2001)
    pos = smooth_user_curve(t)
    path = tmp_path / "my_path.csv"
    lines = ["t,Z_um,theta_x_urad,theta_y_urad", "# a comment", ""]
    lines += [f"{ti:.6f},{p[0] * 1e6:.9f},{p[1] * 1e6:.9f},{p[2] * 1e6:.9f}"
              for ti, p in zip(t, pos, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    ref = from_csv(path, dt_out=1e-4, lead_in=0.5, dwell=0.2)
    assert ref.name == "my_path"
    assert ref.info["source"] == str(path)
    np.testing.assert_allclose(ref.pos[ref.metric_start:],
                               smooth_user_curve(np.arange(20001) * 1e-4), atol=1e-14)
    # Without a header, through load_reference.
    bare = tmp_path / "bare.csv"
    bare.write_text("\n".join(lines[3:]))
    ref2 = load_reference(bare, dwell=0.1)
    assert ref2.name == "bare"
    assert ref2.metric_start == 6000
    np.testing.assert_allclose(ref2.pos[6000:], ref.pos[7000:], rtol=0, atol=1e-20)
    ref3 = load_reference(str(bare))
    np.testing.assert_allclose(ref3.pos, ref.pos, rtol=0, atol=1e-20)


def test_load_reference_by_name() -> None:
    ref = load_reference("spiral", duration=1.0, n_turns=1)
    assert ref.name == "spiral"
    assert ref.info["options"]["n_turns"] == 1
    with pytest.raises(ValueError, match=r"unknown reference 'circle'; allowed: star, logo"):
        load_reference("circle")
    with pytest.raises(FileNotFoundError, match="nothere.csv"):
        load_reference("nothere.csv")


# ------------------------------------------------------------------- errors
def write(tmp_path, text: str):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    return path


def test_errors_make_reference() -> None:
    with pytest.raises(ValueError, match=r"unknown reference name 'stra'; allowed: star, logo"):
        make_reference("stra")
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match=rf"duration={bad!r} must be a finite number > 0"):
            make_reference("star", duration=bad)
    with pytest.raises(ValueError, match=r"amplitude=.*shape \(3,\).*got shape \(2,\)"):
        make_reference("star", amplitude=[1e-6, 1e-5])
    with pytest.raises(ValueError, match=r"amplitude=\[1e-06, 0.0, 1e-05\] must be finite and > 0"):
        make_reference("star", amplitude=[1e-6, 0.0, 1e-5])
    with pytest.raises(ValueError, match=r"amplitude=.*nan.* must be finite and > 0"):
        make_reference("logo", amplitude=[1e-6, math.nan, 1e-5])
    with pytest.raises(ValueError, match=r"amplitude=\[1e-06, -1e-05, 1e-05\] must be finite"):
        make_reference("logo", amplitude=[1e-6, -1e-5, 1e-5])
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['foo'\] for reference 'star'; "
                                         r"allowed: \['corner', 'n_loops', 'ramp', 'ratio'\]"):
        make_reference("star", foo=1)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['n_turns'\] for reference 'sine'"):
        make_reference("sine", n_turns=2)
    with pytest.raises(ValueError, match="dt=0 must be a finite number > 0"):
        make_reference("star", dt=0)
    with pytest.raises(ValueError, match="lead_in=-0.1 must be a finite number >= 0"):
        make_reference("star", lead_in=-0.1)
    with pytest.raises(ValueError, match="n_loops=0 must be an integer >= 1"):
        make_reference("star", n_loops=0)
    with pytest.raises(ValueError, match=r"actuator=3 must be 0, 1, 2 or None"):
        make_reference("chirp", actuator=3)
    with pytest.raises(ValueError, match="staircase duration is derived"):
        make_reference("staircase", duration=3.0)
    with pytest.raises(ValueError, match=r"step=\(1e-08, 0, 1e-07\) must be finite and > 0"):
        make_reference("staircase", step=(1e-8, 0, 1e-7))
    with pytest.raises(ValueError, match="seed=-1 must be an integer >= 0"):
        make_reference("random", seed=-1)
    with pytest.raises(ValueError, match=r"max_freq=0.01 must be a finite number >= 0.05"):
        make_reference("random", max_freq=0.01)
    with pytest.raises(ValueError, match="too short for dt"):
        make_reference("staircase", transition=1e-4)


def test_errors_from_array() -> None:
    t = np.linspace(0.0, 1.0, 10)
    good = smooth_user_curve(t)
    with pytest.raises(ValueError, match=r"pos must have shape \(n, 3\).*got shape \(10, 2\)"):
        from_array(good[:, :2], t=t)
    with pytest.raises(ValueError, match=r"got shape \(30,\)"):
        from_array(good.ravel(), t=t)
    with pytest.raises(ValueError, match="at least 4 samples for a cubic spline, got 3"):
        from_array(good[:3], t=t[:3])
    bad = good.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite value nan at row 2 \(column theta_x\)"):
        from_array(bad, t=t)
    bad[2, 1] = np.inf
    with pytest.raises(ValueError, match=r"non-finite value inf at row 2"):
        from_array(bad, t=t)
    t_bad = t.copy()
    t_bad[5] = t_bad[4]
    with pytest.raises(ValueError, match=r"t must be strictly increasing; t\[5\]=0.444"):
        from_array(good, t=t_bad)
    t_nan = t.copy()
    t_nan[3] = np.nan
    with pytest.raises(ValueError, match=r"t has a non-finite value nan at row 3"):
        from_array(good, t=t_nan)
    with pytest.raises(ValueError, match=r"t must have shape \(10,\)"):
        from_array(good, t=t[:-1])
    with pytest.raises(ValueError, match="give exactly one of dt"):
        from_array(good)
    with pytest.raises(ValueError, match="give exactly one of dt"):
        from_array(good, t=t, dt=0.1)
    with pytest.raises(ValueError, match="dt=-0.1 must be a finite number > 0"):
        from_array(good, dt=-0.1)
    with pytest.raises(ValueError, match="dt_out=0.0 must be a finite number > 0"):
        from_array(good, t=t, dt_out=0.0)
    with pytest.raises(ValueError, match=r"reference 'big' drives probe"):
        from_array(good * 10, t=t, name="big")


def test_errors_from_csv(tmp_path) -> None:
    rows = "\n".join(f"{0.1 * k},{k * 0.1},{k},{k}" for k in range(6))
    with pytest.raises(FileNotFoundError, match="missing.csv"):
        from_csv(tmp_path / "missing.csv")
    with pytest.raises(ValueError, match=r"bad.csv, line 3: expected 4 columns .* got 3"):
        from_csv(write(tmp_path, "t,Z_um,theta_x_urad,theta_y_urad\n0,0,0,0\n0.1,0,0\n"))
    with pytest.raises(ValueError, match=r"line 2: non-numeric value 'abc' in column Z_um"):
        from_csv(write(tmp_path, "0,0,0,0\n0.1,abc,0,0\n" + rows))
    with pytest.raises(ValueError, match=r"line 1: header .* does not match"):
        from_csv(write(tmp_path, "t,Z_m,theta_x_rad,theta_y_rad\n" + rows))
    with pytest.raises(ValueError, match=r"line 3: non-finite value 'nan' in column theta_y"):
        from_csv(write(tmp_path, "0,0,0,0\n0.1,0,0,0\n0.2,0,0,nan\n" + rows))
    with pytest.raises(ValueError, match="needs at least 4 data rows for a cubic spline, got 2"):
        from_csv(write(tmp_path, "0,0,0,0\n0.1,0,0,0\n"))
    with pytest.raises(ValueError, match=r"t must be strictly increasing"):
        from_csv(write(tmp_path, "0,0,0,0\n0.2,0,0,0\n0.1,0,0,0\n0.3,0,0,0\n"))
    with pytest.raises(ValueError, match=r"unknown argument\(s\) \['amplitude'\]"):
        load_reference(write(tmp_path, rows), amplitude=[1, 1, 1])


def test_reference_validation() -> None:
    z = np.zeros((5, 3))
    with pytest.raises(ValueError, match=r"pos must have shape \(n_steps, 3\)"):
        Reference("x", 1e-4, np.zeros((5, 2)), z, z, 0)
    with pytest.raises(ValueError, match="metric_start=5 must be an integer in"):
        Reference("x", 1e-4, z, z, z, 5)
    with pytest.raises(ValueError, match="dt=0.0 must be a finite number > 0"):
        Reference("x", 0.0, z, z, z, 0)
    ref = Reference("x", 1e-3, z, z, z, 1)
    assert ref.duration == pytest.approx(4e-3)
    np.testing.assert_allclose(ref.t, [0, 1e-3, 2e-3, 3e-3, 4e-3])
    with pytest.raises(AttributeError):
        ref.dt = 1.0  # type: ignore[misc]
