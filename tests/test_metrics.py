import json

import numpy as np
import pytest

from ztt_env import metrics as M
from ztt_env.paper import AXES, paper_results

# --------------------------------------------------------------------------- rmse, max_abs


def _sine_series(n=10_000, amp=(1e-6, 2e-6, 3e-6), cycles=10):
    t = np.arange(n) / n
    return np.stack([a * np.sin(2 * np.pi * cycles * t) for a in amp], axis=1)


def test_rmse_sinusoid_is_amplitude_over_sqrt2():
    amp = np.array([1e-6, 2e-6, 3e-6])
    err = _sine_series(amp=amp)
    np.testing.assert_allclose(M.rmse(err), amp / np.sqrt(2), rtol=1e-9)
    np.testing.assert_allclose(M.max_abs(err), amp, rtol=1e-6)


def test_rmse_constant_offset_and_start():
    err = np.zeros((100, 3))
    err[:50] = 99.0  # lead-in to be skipped
    err[50:] = [1e-6, -2e-6, 3e-6]
    np.testing.assert_allclose(M.rmse(err, start=50), [1e-6, 2e-6, 3e-6])
    np.testing.assert_allclose(M.max_abs(err, start=50), [1e-6, 2e-6, 3e-6])
    np.testing.assert_allclose(M.max_abs(err), [99.0, 99.0, 99.0])


def test_rmse_batched():
    e1 = np.full((20, 3), 2.0)
    e2 = np.full((20, 3), -3.0)
    batch = np.stack([e1, e2])
    out = M.rmse(batch)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out, [[2, 2, 2], [3, 3, 3]])
    np.testing.assert_allclose(M.max_abs(batch, start=5), [[2, 2, 2], [3, 3, 3]])


# --------------------------------------------------------------------------- improvement


def test_improvement_pct_known_pairs():
    assert M.improvement_pct(2.0, 1.0) == pytest.approx(50.0)
    assert M.improvement_pct(1.0, 1.0) == pytest.approx(0.0)
    assert M.improvement_pct(1.0, 1.5) == pytest.approx(-50.0)
    assert isinstance(M.improvement_pct(4.0, 1.0), float)
    out = M.improvement_pct(np.array([1.0, 2.0, 4.0]), np.array([0.25, 1.0, 0.0]))
    np.testing.assert_allclose(out, [75.0, 50.0, 100.0])


def test_improvement_pct_rejects_zero_baseline():
    with pytest.raises(ValueError, match="rmse_baseline"):
        M.improvement_pct(0.0, 1.0)
    with pytest.raises(ValueError, match="rmse_new"):
        M.improvement_pct(1.0, -1.0)


# --------------------------------------------------------------------------- display


def test_to_display_units():
    d = M.to_display([1e-6, 2e-6, 3e-6])
    assert list(d) == list(AXES)
    assert d == pytest.approx({"Z": 1.0, "theta_x": 2.0, "theta_y": 3.0})
    dn = M.to_display([1e-9, 2e-9, 3e-9], scale=M.NANO_SCALE)
    assert dn == pytest.approx({"Z": 1.0, "theta_x": 2.0, "theta_y": 3.0})
    # the display units are the paper's Table 3 units, and each is its scale's prefix
    # on the axis's SI unit (m for Z, rad for the rotations)
    paper_units = paper_results()["units"]
    assert M.DISPLAY_UNITS == {ax: paper_units[ax] for ax in AXES}
    prefix = {1e6: "u", 1e9: "n"}
    for units, scale in ((M.DISPLAY_UNITS, M.DISPLAY_SCALE), (M.NANO_UNITS, M.NANO_SCALE)):
        assert list(units) == list(AXES)
        assert units == {ax: prefix[scale] + ("m" if ax == "Z" else "rad") for ax in AXES}
    with pytest.raises(ValueError, match=r"values_si has shape \(2,\)"):
        M.to_display([1.0, 2.0])


# --------------------------------------------------------------------------- tracking


def test_tracking_metrics_values_and_dict():
    n, start = 200, 50
    rng = np.random.default_rng(0)
    ref = rng.normal(size=(n, 3)) * 1e-6
    q_meas = ref + np.array([1e-6, -2e-6, 0.5e-6])  # constant offsets
    q_true = ref.copy()
    q_true[start:, 0] += 3e-6
    effort = np.tile([1.0, -2.0, 0.5], (n, 1))
    effort[start + 10, 1] = -7.0
    flags = np.zeros(n, dtype=np.int8)
    flags[:start] = 3  # before start: not counted
    flags[start : start + 5] = 1  # saturation
    flags[start + 5 : start + 8] = 2  # probe out
    flags[start + 8] = 3  # both

    tm = M.tracking_metrics(ref, q_meas, q_true, effort, flags, start)
    np.testing.assert_allclose(tm.rmse_measured, [1e-6, 2e-6, 0.5e-6])
    np.testing.assert_allclose(tm.max_error_measured, [1e-6, 2e-6, 0.5e-6])
    np.testing.assert_allclose(tm.rmse_true, [3e-6, 0.0, 0.0], atol=1e-20)
    np.testing.assert_allclose(tm.max_error_true, [3e-6, 0.0, 0.0], atol=1e-20)
    np.testing.assert_allclose(tm.effort_max, [1.0, 7.0, 0.5])
    m = n - start
    np.testing.assert_allclose(
        tm.effort_rms, [1.0, np.sqrt(((m - 1) * 4.0 + 49.0) / m), 0.5]
    )
    assert tm.saturation_count == 6
    assert tm.probe_out_count == 4
    assert tm.n_samples == m

    d = tm.to_dict()
    json.dumps(d)  # serialisable
    assert d["rmse_measured"] == pytest.approx({"Z": 1.0, "theta_x": 2.0, "theta_y": 0.5})
    assert d["max_error_true"]["Z"] == pytest.approx(3.0)
    assert d["effort_max"] == pytest.approx({"Z": 1.0, "theta_x": 7.0, "theta_y": 0.5})
    assert d["saturation_count"] == 6 and d["probe_out_count"] == 4 and d["n_samples"] == m
    assert {ax: d["units"][ax] for ax in AXES} == M.DISPLAY_UNITS  # the numbers' own units

    with pytest.raises(Exception, match="frozen|assign"):
        tm.n_samples = 3  # type: ignore[misc]


def test_tracking_metrics_validation():
    a = np.zeros((10, 3))
    f = np.zeros(10, dtype=int)
    with pytest.raises(ValueError, match="mismatched shapes"):
        M.tracking_metrics(a, np.zeros((9, 3)), a, a, f, 0)
    with pytest.raises(ValueError, match=r"flags has shape \(9,\)"):
        M.tracking_metrics(a, a, a, a, f[:9], 0)
    with pytest.raises(ValueError, match=r"start=10 is out of range; allowed \[0, 9\]"):
        M.tracking_metrics(a, a, a, a, f, 10)


def test_effort_stats_and_count_flags():
    u = np.array([[3.0, -4.0, 0.0], [-3.0, 4.0, 1.0]])
    rms, mx = M.effort_stats(u)
    np.testing.assert_allclose(rms, [3.0, 4.0, np.sqrt(0.5)])
    np.testing.assert_allclose(mx, [3.0, 4.0, 1.0])
    flags = np.array([0, 1, 2, 3, 1, 0], dtype=np.int8)
    assert M.count_flags(flags, 1) == 3
    assert M.count_flags(flags, 2) == 2
    assert M.count_flags(flags, 1, start=4) == 1
    np.testing.assert_array_equal(M.count_flags(np.stack([flags, flags * 0]), 1), [3, 0])
    with pytest.raises(ValueError, match="bit=0"):
        M.count_flags(flags, 0)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize("fn", [M.rmse, M.max_abs])
def test_error_stat_validation(fn):
    with pytest.raises(ValueError, match=r"err has shape \(10, 2\).*expected \(n_steps, 3\)"):
        fn(np.zeros((10, 2)))
    with pytest.raises(ValueError, match=r"err has shape \(10,\)"):
        fn(np.zeros(10))
    bad = np.zeros((10, 3))
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="err contains 1 non-finite"):
        fn(bad)
    with pytest.raises(ValueError, match=r"start=10 is out of range; allowed \[0, 9\]"):
        fn(np.zeros((10, 3)), start=10)
    with pytest.raises(ValueError, match=r"start=-1 is out of range"):
        fn(np.zeros((10, 3)), start=-1)
    with pytest.raises(ValueError, match=r"start=1.5 must be an integer"):
        fn(np.zeros((10, 3)), start=1.5)


# --------------------------------------------------------------------------- hysteresis


def _lagged_sine(phi, cycles=10, n_per_cycle=2000, noise=0.0, seed=0):
    t = np.arange(cycles * n_per_cycle) / n_per_cycle
    r = np.sin(2 * np.pi * t)
    y = np.sin(2 * np.pi * t - phi)
    if noise:
        y = y + np.random.default_rng(seed).normal(scale=noise, size=y.shape)
    return r, y


@pytest.mark.parametrize("phi", [0.01, 0.1])
def test_hysteresis_phase_lag(phi):
    r, y = _lagged_sine(phi)
    h = M.hysteresis_pct(r, y)
    # y(max - min) is 2 within ~phi**2 of sampling; width 2 sin(phi)
    assert h == pytest.approx(100 * np.sin(phi), rel=0.01)


def test_hysteresis_scale_invariant_and_start():
    r, y = _lagged_sine(0.1)
    h = M.hysteresis_pct(r, y)
    assert M.hysteresis_pct(5e-6 * r, 3e-6 * y + 1e-6) == pytest.approx(h, rel=1e-9)
    # a lead-in of garbage before start is ignored
    r2 = np.concatenate([np.zeros(500), r])
    y2 = np.concatenate([np.linspace(-5, 5, 500), y])
    assert M.hysteresis_pct(r2, y2, start=500) == pytest.approx(h, rel=1e-9)


def test_hysteresis_memoryless_is_zero():
    r, _ = _lagged_sine(0.0)
    y = 0.8 * r + 0.1 * r**3  # static non-linearity, no memory
    assert M.hysteresis_pct(r, y) < 1e-6


def test_hysteresis_noise_robust():
    noise, n_bins = 1e-3, 200
    for phi in (0.0, 0.1):
        r, y = _lagged_sine(phi)
        _, yn = _lagged_sine(phi, noise=noise)
        clean, noisy = M.hysteresis_pct(r, y), M.hysteresis_pct(r, yn)
        # 5σ of the noise's effect. The sparsest bin (at r = 0, where the sine is
        # fastest) holds c = n_branch · bin width / π samples of each branch, so a width
        # there is off by σ sqrt(2/c); in % of the output range 2. The range itself
        # grows by at most 5σ at each end, scaling the result by (1 + 5σ).
        n_branch = r.size // 2
        c_min = n_branch * (2 * (1 - 0.02) / n_bins) / np.pi
        bound = 5 * 100 * noise * np.sqrt(2 / c_min) / 2 + clean * 5 * noise
        assert abs(noisy - clean) < bound, (noisy, clean, bound)


def test_hysteresis_axes():
    r, y = _lagged_sine(0.1)
    ref = np.stack([r, 2 * r, 3 * r], axis=1)
    out = np.stack([y, 2 * r, 3 * _lagged_sine(0.01)[1]], axis=1)
    h = M.hysteresis_pct_axes(ref, out)
    assert h.shape == (3,)
    np.testing.assert_allclose(h, [100 * np.sin(0.1), 0.0, 100 * np.sin(0.01)],
                               rtol=0.01, atol=1e-6)


def test_hysteresis_validation():
    r, y = _lagged_sine(0.1, cycles=1)
    with pytest.raises(ValueError, match="same length"):
        M.hysteresis_pct(r, y[:-1])
    with pytest.raises(ValueError, match="rising and falling"):
        M.hysteresis_pct(np.linspace(0, 1, 100), np.linspace(0, 1, 100))
    with pytest.raises(ValueError, match="n_bins=1"):
        M.hysteresis_pct(r, y, n_bins=1)
    with pytest.raises(ValueError, match="output is constant"):
        M.hysteresis_pct(r, np.ones_like(r))
    with pytest.raises(ValueError, match=r"start=\d+ is out of range"):
        M.hysteresis_pct(r, y, start=r.size)
    with pytest.raises(ValueError, match=r"reference has shape \(10, 2\)"):
        M.hysteresis_pct_axes(np.zeros((10, 2)), np.zeros((10, 2)))


# --------------------------------------------------------------------------- staircase


def _staircase(levels, sigma, n_per=5000, seed=1):
    rng = np.random.default_rng(seed)
    y = np.concatenate([np.full(n_per, lv) for lv in levels])
    y = y + rng.normal(scale=sigma, size=y.shape)
    plateaus = [(i * n_per + 100, (i + 1) * n_per) for i in range(len(levels))]
    return y, plateaus


def test_staircase_resolution_six_sigma():
    sigma = 2e-9
    levels = [0.0, 20e-9, 40e-9, 45e-9, 65e-9]
    y, plateaus = _staircase(levels, sigma)
    res = M.staircase_resolution(y, plateaus)
    # 5σ: a pooled σ from `dof` degrees of freedom has relative error 1/sqrt(2 dof); a
    # step, the difference of two plateau means of m samples, has error σ sqrt(2/m)
    dof = sum(b - a - 1 for a, b in plateaus)
    m = plateaus[0][1] - plateaus[0][0]
    rel = 5 / np.sqrt(2 * dof)
    assert res["k_sigma"] == 3.0
    assert res["sigma"] == pytest.approx(sigma, rel=rel)
    assert res["band"] == pytest.approx(3 * sigma, rel=rel)
    assert res["resolution"] == pytest.approx(6 * sigma, rel=rel)
    assert res["resolution"] == pytest.approx(2 * res["band"])
    np.testing.assert_allclose(res["steps"], np.diff(levels), atol=5 * sigma * np.sqrt(2 / m))
    # 5 nm < 12 nm resolution: not distinguishable
    assert res["distinguishable"] == [True, True, False, True]
    json.dumps(res)


def test_staircase_down_steps_and_k():
    y, plateaus = _staircase([0.0, -30e-9, -32e-9], 1e-9)
    res = M.staircase_resolution(y, plateaus, k_sigma=2.0)
    dof = sum(b - a - 1 for a, b in plateaus)
    m = plateaus[0][1] - plateaus[0][0]  # 5σ bounds as in the test above
    assert res["resolution"] == pytest.approx(4e-9, rel=5 / np.sqrt(2 * dof))
    assert res["steps"][0] == pytest.approx(-30e-9, abs=5 * 1e-9 * np.sqrt(2 / m))
    assert res["distinguishable"] == [True, False]


def test_staircase_axes():
    y0, plateaus = _staircase([0.0, 20e-9], 2e-9, seed=1)
    y1, _ = _staircase([0.0, 900e-9], 100e-9, seed=2)
    y2, _ = _staircase([0.0, 900e-9], 50e-9, seed=3)
    out = np.stack([y0, y1, y2], axis=1)
    r = M.staircase_resolution_axes(out, plateaus)
    dof = sum(b - a - 1 for a, b in plateaus)  # 5σ of a pooled σ, as above
    np.testing.assert_allclose(r, 6 * np.array([2e-9, 100e-9, 50e-9]), rtol=5 / np.sqrt(2 * dof))
    r2 = M.staircase_resolution_axes(out, {ax: plateaus for ax in AXES})
    np.testing.assert_allclose(r2, r)
    with pytest.raises(ValueError, match="lacks axes"):
        M.staircase_resolution_axes(out, {"Z": plateaus})


def test_staircase_validation():
    y = np.zeros(100)
    with pytest.raises(ValueError, match=r"plateau \(90, 120\) is out of range"):
        M.staircase_resolution(y, [(0, 10), (90, 120)])
    with pytest.raises(ValueError, match="plateaus is empty"):
        M.staircase_resolution(y, [])
    with pytest.raises(ValueError, match="k_sigma=0"):
        M.staircase_resolution(y, [(0, 10)], k_sigma=0)
    with pytest.raises(ValueError, match=r"output has shape \(100, 1\)"):
        M.staircase_resolution(y[:, None], [(0, 10)])
