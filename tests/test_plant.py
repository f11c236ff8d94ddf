"""Physics of the plant chain (docs/model.md §2), checked against independent computations."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from ztt_env import RandomizationSpec, StageParams
from ztt_env.metrics import hysteresis_pct
from ztt_env.paper import paper_results
from ztt_env.plant import Plant, allocation_matrix, pack_params, simulate_open_loop

AXES = ("Z", "theta_x", "theta_y")
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "paper" / "paper_results.json"


def paper_tf(ax: int) -> tuple[np.ndarray, np.ndarray]:
    tf = paper_results()["system_identification"]["transfer_functions"][AXES[ax]]
    return np.array(tf["num"]) * 1e-6, np.array(tf["den"])  # SI: m (or rad) per effort unit


def test_shipped_paper_copy_matches_shared() -> None:
    if not SHARED.exists():
        pytest.skip(f"{SHARED} not present (users have no shared/)")
    shipped = paper_results()
    assert shipped == json.loads(SHARED.read_text())


def test_defaults_follow_paper_tf() -> None:
    p = StageParams()
    for ax in range(3):
        num, den = paper_tf(ax)
        assert p.omega[ax] ** 2 == pytest.approx(den[2], rel=1e-12)
        assert 2 * p.zeta[ax] * p.omega[ax] == pytest.approx(den[1], rel=1e-12)
        assert p.dc_gain[ax] == pytest.approx(num[0] / den[2], rel=1e-12)
    assert np.allclose(np.asarray(p.jinv), paper_results()["inverse_kinematics_Jinv"]["rows"])
    sensors = paper_results()["sensors"]
    assert p.adc_lsb == pytest.approx(sensors["range_um"] * 1e-6 / 2 ** sensors["adc_bits"])


# --------------------------------------------------------------- linear plant vs TF
# a sweep across the band, plus each axis's resonance as the paper reports it
FREQS = sorted([1.0, 5.0, 20.0, 60.0, 100.0, 140.0, 220.0, 250.0,
                *paper_results()["system_identification"]["resonance_hz"].values()])


@pytest.mark.parametrize("ax", [0, 1, 2])
def test_frequency_response_matches_transfer_function(ax: int) -> None:
    """Lock-in FRF of the ideal plant vs the continuous TF (scipy.signal.freqs).

    The effort is held over each sample (ZOH), so the sampled response is the
    continuous TF times the hold's response (1 - e^{-jwT}) / (jwT); aliasing is
    below 1e-3 here. Tolerance: 1 % in gain, 1 degree in phase.
    """
    p = StageParams.ideal()
    dt = p.dt
    num, den = paper_tf(ax)
    n_settle = int(1.5 / dt)  # > 10 time constants 2/den1
    for f in FREQS:
        n_per = int(round(max(1.0, 4.0 / f) / dt))
        n = n_settle + n_per
        t = np.arange(n) * dt
        u = np.zeros((n, 3))
        u[:, ax] = np.sin(2 * np.pi * f * t)
        y = simulate_open_loop(u, p, seed=0).q_true[0, n_settle:, ax]
        tt = t[n_settle:]
        basis = np.column_stack([np.sin(2 * np.pi * f * tt), np.cos(2 * np.pi * f * tt)])
        a, b = np.linalg.lstsq(basis, y, rcond=None)[0]
        g_sim = complex(a, b)  # y = Re{g e^{jwt}}/j form: a sin + b cos
        w = 2 * np.pi * f
        _, h = signal.freqs(num, den, worN=[w])
        hold = (1 - np.exp(-1j * w * dt)) / (1j * w * dt)
        g_ref = h[0] * hold
        # a sin(wt) + b cos(wt) = Im{(a + j b) e^{jwt}}: complex gain a + j b
        assert abs(g_sim) == pytest.approx(abs(g_ref), rel=0.01), f"gain at {f} Hz"
        dphi = np.degrees(np.angle(g_sim / g_ref))
        assert abs(dphi) < 1.0, f"phase at {f} Hz off by {dphi:.3f} deg"


@pytest.mark.parametrize("ax", [0, 1, 2])
def test_step_response_matches_scipy_zoh(ax: int) -> None:
    p = StageParams.ideal()
    num, den = paper_tf(ax)
    n = 3000
    u = np.zeros((n, 3))
    u[:, ax] = 2.0
    y = simulate_open_loop(u, p, seed=0).q_true[0, :, ax]
    ss = signal.tf2ss(num * 1e6, den)  # well-conditioned: µm (µrad) per effort unit
    ad, bd, cd, dd, _ = signal.cont2discrete(ss, p.dt, method="zoh")
    _, yd, _ = signal.dlsim((ad, bd, cd, dd, p.dt), u[:, ax])
    yd = 1e-6 * yd
    yd = np.squeeze(yd)
    scale = np.max(np.abs(yd))
    # row k holds the pose at t_k, as dlsim's y[k]
    assert np.max(np.abs(y - yd)) / scale < 1e-9


def test_dc_gain_without_coupling_or_hysteresis() -> None:
    p = StageParams.ideal()
    u_const = np.array([3.0, -5.0, 2.0])
    res = simulate_open_loop(np.tile(u_const, (30000, 1)), p, seed=0)
    q = res.q_true[0, -1]
    assert np.allclose(q, np.asarray(p.dc_gain) * u_const, rtol=1e-9, atol=0)
    assert np.allclose(res.q_meas[0, -1], q, rtol=1e-9)  # ideal sensors


def test_kinematics_inverse_and_coupling() -> None:
    p = StageParams.ideal(cross_coupling=True)
    jinv = np.asarray(p.jinv)
    assert np.allclose(jinv @ np.linalg.inv(jinv), np.eye(3), atol=1e-12)
    c = np.asarray(p.coupling)
    expected = np.linalg.inv(jinv) @ (np.eye(3) + c) @ jinv @ np.diag(p.dc_gain)
    measured = np.zeros((3, 3))
    for i in range(3):
        u = np.zeros((30000, 3))
        u[:, i] = 1.0
        measured[:, i] = simulate_open_loop(u, p, seed=0).q_true[0, -1]
    assert np.allclose(measured, expected, rtol=1e-8, atol=1e-15)
    off = ~np.eye(3, dtype=bool)
    assert np.all(measured[off] != 0.0)
    # θx <-> θy coupling is the largest: ~11 % of the θx diagonal with C = ±0.03
    assert np.abs(measured[off]).max() > 0.05 * np.abs(np.diag(measured)).min()
    # and without coupling the off-diagonal responses vanish
    p0 = p.replace(cross_coupling=False)
    u = np.zeros((30000, 3))
    u[:, 1] = 1.0
    q = simulate_open_loop(u, p0, seed=0).q_true[0, -1]
    assert abs(q[0]) < 1e-18 and abs(q[2]) < 1e-18


# --------------------------------------------------------------------- hysteresis
def _voltage_cycle_efforts(p: StageParams, volts: np.ndarray) -> np.ndarray:
    """Efforts that put the same voltage ``volts`` (n,) on all three actuators."""
    alloc = allocation_matrix(p)
    dv = np.column_stack([volts - p.v_bias] * 3)
    return np.linalg.solve(alloc, dv.T).T


def test_bouc_wen_full_cycle_width_and_stroke() -> None:
    p = StageParams(sensor_noise=False, quantization=False, cross_coupling=False)
    n = 40000  # 4 s per sweep: quasi-static against the 113 Hz mode
    up = np.linspace(50.0, 100.0, n // 2)
    cyc = np.concatenate([up, np.linspace(100.0, 0.0, n), np.linspace(0.0, 100.0, n),
                          np.linspace(100.0, 0.0, n)])
    res = simulate_open_loop(_voltage_cycle_efforts(p, cyc), p, seed=0)
    v = res.volts[0, :, 0]
    assert v.min() == pytest.approx(0.0, abs=1e-9) and v.max() == pytest.approx(100.0)
    delta = (np.asarray(p.jinv) @ res.q_true[0].T).T[:, 0]  # quasi-static stroke of PEA 1
    last = slice(len(cyc) - 2 * n, len(cyc))
    stroke = delta[last].max() - delta[last].min()
    act = paper_results()["actuators"]  # the paper's stroke over its voltage range
    assert v.max() - v.min() == pytest.approx(np.ptp(act["voltage_range_V"]))
    assert stroke == pytest.approx(act["stroke_um"] * 1e-6, rel=0.01)
    width = hysteresis_pct(v[last], delta[last])
    # docs/model.md: about 11 % of range at full stroke (measured: 11.4 %)
    assert 9.5 < width < 12.5, width


def test_bouc_wen_small_signal_loop_is_narrower() -> None:
    p = StageParams(sensor_noise=False, quantization=False, cross_coupling=False)
    n = 20000
    t = np.arange(3 * n) / n
    v = 50.0 + 5.0 * np.sin(2 * np.pi * t)
    res = simulate_open_loop(_voltage_cycle_efforts(p, v), p, seed=0)
    delta = (np.asarray(p.jinv) @ res.q_true[0].T).T[:, 0]
    width = hysteresis_pct(res.volts[0, n:, 0], delta[n:])
    assert 0.5 < width < 5.0, width  # "a few % at small signal"


# ------------------------------------------------------------------------ sensors
def test_quantisation_step_and_probe_clip() -> None:
    p = StageParams(sensor_noise=False, hysteresis=False)
    n = 4000
    u = np.zeros((n, 3))
    u[:, 0] = np.linspace(0.0, 3.0, n)  # slow Z ramp of ~2 µm
    res = simulate_open_loop(u, p, seed=0)
    gaps = p.gap0 + res.q_meas[0] @ p.probe_geometry.T
    codes = gaps / p.adc_lsb
    assert np.max(np.abs(codes - np.round(codes))) < 1e-6
    dg = np.diff(gaps[:, 0])
    steps = dg[np.abs(dg) > 0.5 * p.adc_lsb] / p.adc_lsb
    assert steps.size > 10
    assert np.allclose(steps, np.round(steps), atol=1e-6)
    assert not res.probe_out.any()
    # drive Z 1.6x past the gap headroom: the reading clips and the flag rises
    headroom = (p.probe_range - p.gap0) / p.probe_geometry[:, 0].max()  # Z to reach the end
    u2 = np.tile([1.6 * headroom / p.dc_gain[0], 0.0, 0.0], (8000, 1))
    res2 = simulate_open_loop(u2, p, seed=0)
    assert res2.probe_out[0, -1]
    gaps2 = p.gap0 + res2.q_meas[0, -1] @ p.probe_geometry.T
    assert np.all(gaps2 <= p.probe_range + 1e-15)
    assert np.any(np.isclose(gaps2, p.probe_range, atol=p.adc_lsb))


N_REST = 200_000  # samples at rest in the noise tests


def _noise_std(p: StageParams) -> np.ndarray:
    """σ of the reconstructed pose at rest: the gap noise through ``M⁻¹``.

    Each gap carries white noise σ plus the ADC's rounding error, uniform over
    one LSB (variance LSB²/12, independent of the noise for σ >> LSB); the
    pose is ``M⁻¹`` times the gaps, so each axis's variance is the gap variance
    times the sum of squares of its row of ``M⁻¹``.
    """
    var_gap = p.noise_std**2 + (p.adc_lsb**2 / 12.0 if p.quantization else 0.0)
    m_inv = np.linalg.inv(p.probe_geometry)
    return np.sqrt(var_gap * np.sum(m_inv**2, axis=1))


def test_noise_level_at_rest() -> None:
    p = StageParams(quantization=True)
    n = N_REST
    q = simulate_open_loop(np.zeros((n, 3)), p, seed=3).q_meas[0]
    expected = _noise_std(p)
    m_inv = np.linalg.inv(p.probe_geometry)
    assert np.sqrt(np.sum(m_inv[0] ** 2)) == pytest.approx(1 / np.sqrt(3), rel=1e-9)
    assert np.sqrt(np.sum(m_inv[1] ** 2)) == pytest.approx(1 / (p.probe_radius * np.sqrt(1.5)),
                                                           rel=1e-9)
    # 5σ of the estimates from n white Gaussian samples: a sample std has relative
    # standard error 1/sqrt(2n), a mean the standard error σ/sqrt(n)
    np.testing.assert_allclose(q.std(axis=0), expected, rtol=5 / np.sqrt(2 * n))
    assert np.all(np.abs(q.mean(axis=0)) < 5 * expected / np.sqrt(n))
    # white: the lag-1 autocorrelation of each reading is 0 within 5/sqrt(n) (its 5σ)
    for ax in range(3):
        z = q[:, ax] - q[:, ax].mean()
        assert abs(np.dot(z[1:], z[:-1]) / np.dot(z, z)) < 5 / np.sqrt(n)


def test_default_probe_radius_reproduces_the_papers_noise_bands() -> None:
    """At rest, the Z/θ noise ratio equals the paper's ±4 nm against ±250/230 nrad.

    The default radius is derived from that ratio (docs/model.md); this checks
    the derivation on the simulated readings, quantisation included, and that
    the 15 mm radius of the original design puts θ's band 23.6/15 ≈ 1.57x wider.
    """
    bands = paper_results()["staircase_resolution_test"]["resolution_plus_minus_in_abstract"]
    band_z = bands["Z_nm"] * 1e-9
    band_theta = 0.5 * (bands["theta_x_nrad"] + bands["theta_y_nrad"]) * 1e-9
    n = N_REST
    for radius in (None, 0.015):
        p = StageParams() if radius is None else StageParams(probe_radius=radius)
        std = simulate_open_loop(np.zeros((n, 3)), p, seed=5).q_meas[0].std(axis=0)
        k = band_z / std[0]  # the multiple of σ that makes Z's band ±4 nm
        # θ's band at that k against the paper's: std(θ) ∝ 1/R, so it is R_default / R.
        # The θ/Z ratio of two std estimates from n samples (independent: orthogonal rows
        # of M⁻¹ on i.i.d. gaps, each with relative error 1/sqrt(2n)) has relative error
        # 1/sqrt(n): tolerance 5/sqrt(n)
        theta_over_paper = StageParams().probe_radius / p.probe_radius
        for ax in (1, 2):
            assert k * std[ax] / band_theta == pytest.approx(theta_over_paper,
                                                             rel=5 / np.sqrt(n))
    p = StageParams()
    k = band_z / _noise_std(p)[0]
    assert 3.0 < k < 4.0  # σ = 2 nm: the ± band is between 3 and 4 σ of the Z reading


def test_noise_is_gaussian() -> None:
    from scipy import stats

    p = StageParams(quantization=False)
    n = N_REST
    z = simulate_open_loop(np.zeros((n, 3)), p, seed=1).q_meas[0, :, 0]
    z = (z - z.mean()) / z.std()
    # 5σ bounds for n Gaussian samples: the sample kurtosis has variance 24/n, the
    # fraction beyond 3σ is binomial with p = 2 sf(3)
    assert np.mean(z**4) == pytest.approx(3.0, abs=5 * np.sqrt(24 / n))
    tail = 2 * stats.norm.sf(3.0)
    assert np.mean(np.abs(z) > 3) == pytest.approx(tail, abs=5 * np.sqrt(tail * (1 - tail) / n))


def test_velocity_estimate_tracks_true_rate() -> None:
    p = StageParams.ideal()
    n = 20000
    t = np.arange(n) * p.dt
    u = np.zeros((n, 3))
    u[:, 0] = np.sin(2 * np.pi * 2.0 * t)
    res = simulate_open_loop(u, p, seed=0)
    vel_true = np.gradient(res.q_true[0, :, 0], p.dt)
    # 500 Hz low-pass + half-sample delay: small lag at 2 Hz
    err = res.vel[0, 5000:, 0] - vel_true[5000:]
    assert np.sqrt(np.mean(err**2)) < 0.02 * np.sqrt(np.mean(vel_true[5000:] ** 2))


# --------------------------------------------------------------------- saturation
def test_amplifier_saturation_clips_and_flags() -> None:
    p = StageParams()
    u = np.tile([-2000.0, 0.0, 0.0], (100, 1))  # Z effort far beyond the stroke
    res = simulate_open_loop(u, p, seed=0)
    assert res.saturated.all()
    assert res.volts.min() >= p.v_min and res.volts.max() <= p.v_max
    assert np.isclose(res.volts[0, -1], p.v_max).all() or np.isclose(res.volts[0, -1],
                                                                     p.v_min).any()
    small = simulate_open_loop(np.zeros((100, 3)), p, seed=0)
    assert not small.saturated.any()
    noclip = simulate_open_loop(u, p.replace(amplifier_clip=False), seed=0)
    assert not noclip.saturated.any() and noclip.volts.max() > p.v_max


# ---------------------------------------------------------------- determinism, batch
def test_same_seed_bit_identical_different_seed_differs() -> None:
    u = np.random.default_rng(0).normal(0, 3, size=(5000, 3))
    a = simulate_open_loop(u, seed=7)
    b = simulate_open_loop(u, seed=7)
    c = simulate_open_loop(u, seed=8)
    assert np.array_equal(a.q_meas, b.q_meas) and np.array_equal(a.q_true, b.q_true)
    assert not np.array_equal(a.q_meas, c.q_meas)
    assert np.array_equal(a.q_true, c.q_true)  # noise does not feed the open-loop plant


def test_batch_equals_single_runs() -> None:
    rng = np.random.default_rng(1)
    params = [StageParams().randomize(rng) for _ in range(4)]
    seeds = [11, 12, 13, 14]
    u = rng.normal(0, 3, size=(4, 3000, 3))
    batch = Plant(params, seed=seeds).run(u)
    for i in range(4):
        single = Plant(params[i], seed=seeds[i]).run(u[i])
        assert np.array_equal(batch.q_meas[i], single.q_meas[0])
        assert np.array_equal(batch.volts[i], single.volts[0])
        assert np.array_equal(batch.flags[i], single.flags[0])


def test_step_and_advance_agree_with_run() -> None:
    u = np.random.default_rng(2).normal(0, 3, size=(200, 3))
    run = Plant(seed=5).run(u)
    stepped = Plant(seed=5)
    meas = [stepped.step(u[k])[0][0] for k in range(200)]
    assert np.array_equal(np.array(meas)[:-1], run.q_meas[0, 1:])
    adv = Plant(seed=5)
    adv.advance(u)
    assert np.array_equal(adv.state.q_meas, stepped.state.q_meas)


# --------------------------------------------------------------------- randomize
def test_randomize_seeded_and_valid() -> None:
    p = StageParams()
    a = p.randomize(np.random.default_rng(3))
    b = p.randomize(np.random.default_rng(3))
    c = p.randomize(np.random.default_rng(4))
    assert a == b and a != c and a != p
    for ax in range(3):
        assert abs(a.omega[ax] / p.omega[ax] - 1) <= 0.1 + 1e-12
    off = ~np.eye(3, dtype=bool)
    assert np.all(np.abs(np.asarray(a.coupling)[off]) <= 0.05)
    assert 0.5 * p.noise_std <= a.noise_std <= 2 * p.noise_std
    assert p.randomize(0, RandomizationSpec.none()).omega == p.omega


# --------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"dt": -1e-4}, r"dt=-0\.0001"),
        ({"zeta": (0.1, 1.5, 0.1)}, r"zeta=.*1\.5"),
        ({"omega": (1.0, 2.0)}, r"omega must have shape \(3,\)"),
        ({"noise_std": float("nan")}, r"noise_std=nan"),
        ({"v_bias": 120.0}, r"v_bias=120\.0 must be a finite number in \(0, 100\)"),
        ({"adc_bits": 40}, r"adc_bits=40"),
        ({"gap0": 60e-6}, r"gap0=6e-05"),
        ({"bw_gamma": 0.05}, r"bw_gamma=0\.05"),
        ({"coupling": ((0.1, 0, 0), (0, 0, 0), (0, 0, 0))}, r"coupling diagonal"),
        ({"nonsense": 1}, r"unknown StageParams field.*nonsense"),
    ],
)
def test_bad_params_raise(changes: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        StageParams().replace(**changes)


def test_bad_efforts_raise() -> None:
    with pytest.raises(ValueError, match=r"shape \(10, 2\)"):
        simulate_open_loop(np.zeros((10, 2)))
    u = np.zeros((10, 3))
    u[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite value nan at index \(0, 4, 1\)"):
        simulate_open_loop(u)
    with pytest.raises(ValueError, match=r"seed sequence has shape"):
        Plant(n_envs=2, seed=[1, 2, 3])


def test_packed_vector_is_finite() -> None:
    assert np.all(np.isfinite(pack_params(StageParams())))
    assert math.isclose(pack_params(StageParams.ideal())[16], StageParams().stroke_per_volt)


def test_check_series_returns_writable_c_arrays() -> None:
    """A (n, 3) series is broadcast to (1, n, 3); the kernels must get a writable C array
    (numba compiles a separate specialisation, seconds long, for read-only arrays)."""
    from ztt_env.plant.api import check_series

    out = check_series("effort", np.zeros((5, 3)), 1, 5)
    assert out.shape == (1, 5, 3) and out.flags.writeable and out.flags.c_contiguous
    with pytest.raises(ValueError, match=r"effort has shape \(5, 2\)"):
        check_series("effort", np.zeros((5, 2)), 1, 5)
    with pytest.raises(ValueError, match=r"non-finite value nan at index \(0, 2, 1\)"):
        bad = np.zeros((5, 3))
        bad[2, 1] = np.nan
        check_series("effort", bad, 1, 5)


