"""The paper's controllers: laws, observer, disturbance rejection and the paper check."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from baselines import (
    PID,
    SMC,
    SMCNDO,
    PIDGains,
    SMCGains,
    SMCNDOGains,
    make_controller,
    simulate,
    simulate_batch,
)
from ztt_env import StageParams, nominal_model
from ztt_env.metrics import tracking_metrics
from ztt_env.paper import AXES, paper_results
from ztt_env.plant import Plant
from ztt_env.references import EVALUATION_NAMES, Reference, make_reference

CTRLS = ("pid", "smc", "smc_ndo")


def smooth_ref(dt: float, seconds: float, amp: np.ndarray, f: float = 1.0) -> Reference:
    n = int(round(seconds / dt))
    t = np.arange(n) * dt
    w = 2 * np.pi * f
    pos = amp * (1 - np.cos(w * t))[:, None]
    vel = amp * w * np.sin(w * t)[:, None]
    acc = amp * w * w * np.cos(w * t)[:, None]
    return Reference("cosine", dt, pos, vel, acc, n // 4, {})


def test_paper_gains_are_defaults() -> None:
    g = paper_results()["table2_gains"]
    assert PIDGains.paper() == PIDGains() and PIDGains.paper().ki == (g["PID"]["ki"],) * 3
    assert SMCNDOGains.paper().l == (g["SMC-NDO"]["l"],) * 3
    assert SMCGains.paper().lambda_i == (g["SMC"]["lambda_i"],) * 3


def test_nominal_model_from_transfer_functions() -> None:
    m = nominal_model()
    tfs = paper_results()["system_identification"]["transfer_functions"]
    for ax, name in enumerate(AXES):
        assert m.m[ax] == pytest.approx(1 / (tfs[name]["num"][0] * 1e-6))
        assert m.k[ax] / m.m[ax] == pytest.approx(tfs[name]["den"][2])
    # the NDO converges at l/m = l b0 (TF b0 / (s² + a1 s + a0), so m = 1/b0)
    l_gain = paper_results()["table2_gains"]["SMC-NDO"]["l"]
    b0 = np.array([tfs[name]["num"][0] * 1e-6 for name in AXES])
    np.testing.assert_allclose(l_gain / m.m, l_gain * b0, rtol=1e-12)


@pytest.mark.parametrize("name", ["smc", "smc_ndo"])
def test_smc_tracks_ideal_plant_up_to_sampling_error(name: str) -> None:
    """On the ideal plant the only error left is the ZOH sampling error: O(dt).

    The laws are continuous-time (paper Eqs. 4-6, 9-14) applied at 10 kHz with a
    held effort, so exact tracking is reached only as dt -> 0: the error
    halves with dt (first-order convergence) and is ~1e-4 of the motion at
    10 kHz for SMC, ~1e-5 for SMC-NDO.
    """
    amp = np.array([2e-6, 50e-6, 30e-6])
    errs = []
    for dt in (1e-4, 5e-5):
        ref = smooth_ref(dt, 3.0, amp)
        r = simulate(ref, make_controller(name, dt=dt),
                     StageParams.ideal(dt=dt, velocity_filter=False))
        errs.append(np.abs(r.error_true[ref.n_steps // 2:]).max(axis=0) / amp)
    ratio = errs[0] / errs[1]
    assert np.allclose(ratio, 2.0, rtol=0.05), ratio
    assert np.all(errs[0] < (1.2e-4 if name == "smc" else 1.2e-5)), errs[0]


def test_pid_ramp_error_is_velocity_error_constant() -> None:
    p = StageParams.ideal()
    n = 60000
    t = np.arange(n) * p.dt
    v = np.array([2e-6, 20e-6, 20e-6])  # m/s, rad/s
    ramp = np.clip(t - 0.5, 0, None)[:, None] * v
    vel = (t >= 0.5)[:, None] * v
    ref = Reference("ramp", p.dt, ramp, vel, np.zeros_like(ramp), 0, {})
    r = simulate(ref, PID(), p)
    e_ss = r.error_true[-1]
    kv = np.asarray(p.dc_gain) * PIDGains.paper().ki[0]  # K_v = G0 ki [1/s]
    assert np.allclose(e_ss, -v / kv, rtol=0.05), (e_ss, -v / kv)


@pytest.mark.parametrize("ax", [0, 1, 2])
def test_ndo_converges_at_l_over_m(ax: int) -> None:
    """Observer alone: the stage is pushed by an unknown step; d_hat -> d at l/m.

    Raw backward-difference velocity (the 500 Hz filter's lag lets the plant's
    own ringing into d_hat, which then decays at the modal rate instead).
    """
    p = StageParams.ideal(velocity_filter=False)
    plant = Plant(p, seed=0)
    ctrl = SMCNDO()
    z3 = np.zeros(3)
    k0, n = 100, 3000
    dhat = np.empty(n)
    for k in range(n):
        ctrl(plant.state.q_meas[0], plant.state.vel[0], z3, z3, z3)
        dhat[k] = ctrl.disturbance_estimate[ax]
        ctrl.observe(z3, False)  # the observer is told no effort is applied
        d = np.zeros(3)
        if k >= k0:
            d[ax] = 1.0
        plant.step(d)
    err = 1.0 - dhat[k0 + 2:]
    tt = np.arange(err.size) * p.dt
    mask = (err > 1e-3) & (err < 0.5)
    rate = -np.polyfit(tt[mask], np.log(err[mask]), 1)[0]
    expected = SMCNDOGains.paper().l[ax] / nominal_model().m[ax]
    assert rate == pytest.approx(expected, rel=0.10)


def _step_disturbance_response(name: str, ax: int) -> tuple[float, float]:
    p = StageParams.ideal()
    n, k0 = 20000, 5000
    zeros = np.zeros((n, 3))
    ref = Reference("rest", p.dt, zeros, zeros, zeros, 0, {})
    d = np.zeros((n, 3))
    d[k0:, ax] = 1.0
    e = np.abs(simulate(ref, make_controller(name), p, disturbance=d).error_true[k0:, ax])
    return float(e.max()), float(e.sum() * p.dt)


@pytest.mark.parametrize("ax", [0, 1, 2])
def test_step_disturbance_rejection(ax: int) -> None:
    """A unit step of unknown effort on one axis (ideal plant).

    Measured: the NDO lowers the peak error of the SMC by 10-12 %; the
    integrated error of SMC and SMC-NDO agree within 10 %. PID rejects an input
    step best here: it keeps the flexure's stiffness, which SMC cancels with
    its ``k x1`` term (its own stiffness m λi/λd is ~4x lower), so the same
    effort deflects the SMC loops further (see the issue note).
    """
    pk = {c: _step_disturbance_response(c, ax) for c in CTRLS}
    g0 = StageParams().dc_gain[ax]
    assert pk["smc_ndo"][0] < 0.92 * pk["smc"][0]
    assert abs(pk["smc_ndo"][1] / pk["smc"][1] - 1) < 0.10
    assert pk["pid"][0] < 3.0 * g0 < pk["smc"][0]
    for c in CTRLS:  # every loop rejects the step: error back near zero
        assert pk[c][1] < 0.5 * g0


def test_python_law_matches_compiled_loop() -> None:
    ref = make_reference("star", duration=2.0)
    n = 1500
    short = Reference(ref.name, ref.dt, ref.pos[:n], ref.vel[:n], ref.acc[:n], 0, {})
    p = StageParams()
    for name in CTRLS:
        res = simulate(short, make_controller(name), p, seed=4)
        plant = Plant(p, seed=4)
        ctrl = make_controller(name)
        u = np.empty((n, 3))
        for k in range(n):
            u[k] = ctrl(plant.state.q_meas[0], plant.state.vel[0], short.pos[k], short.vel[k],
                        short.acc[k])
            _, flags = plant.step(u[k])
            ctrl.observe(u[k], bool(flags[0] & 1))
        assert np.array_equal(u, res.effort), name  # the same compiled law: bit for bit


def _paper_law(name: str, dt: float, inputs: np.ndarray, sat: np.ndarray) -> np.ndarray:
    """The paper's laws written out in numpy (Eqs. 4-6 and 9-14; PID with anti-windup).

    ``inputs`` (n, 5, 3): measured pose, velocity, reference pose, velocity and
    acceleration per sample; ``sat`` (n,): the amplifier clipped on that sample.
    The effort applied is the law's own output.
    """
    g = paper_results()["table2_gains"][{"pid": "PID", "smc": "SMC", "smc_ndo": "SMC-NDO"}[name]]
    tfs = paper_results()["system_identification"]["transfer_functions"]
    b0 = np.array([tfs[a]["num"][0] * 1e-6 for a in AXES])  # TF b0/(s² + a1 s + a0)
    m = 1.0 / b0
    c = np.array([tfs[a]["den"][1] for a in AXES]) * m
    k = np.array([tfs[a]["den"][2] for a in AXES]) * m
    integ, z, sat_prev = np.zeros(3), np.zeros(3), False
    out = np.empty((len(inputs), 3))
    for i, (q, qd, r, rd, rdd) in enumerate(inputs):
        e, ed = q - r, qd - rd
        if name == "pid":
            if not sat_prev:  # conditional integration: frozen after a clipped sample
                integ = integ + e * dt
            u = -(g["kp"] * e + g["ki"] * integ + g["kd"] * ed)
        else:
            integ = integ + e * dt
            lp, li, ld = g["lambda_p"], g["lambda_i"], g["lambda_d"]
            s = lp * e + li * integ + ld * ed
            u = (c * qd + k * q + m * rdd - m * (li / ld) * e - m * (lp / ld) * ed
                 - g["a1"] * s - g["a2"] * np.tanh(s))
            if name == "smc_ndo":
                lg = g["l"]
                u = u - (z + lg * qd)
                f = -(c / m) * qd - (k / m) * q
                z = z + dt * (-(lg / m) * z - (lg / m) * (lg * qd) - lg * f - (lg / m) * u)
        sat_prev = bool(sat[i])
        out[i] = u
    return out


@pytest.mark.parametrize("name", CTRLS)
def test_controllers_follow_the_papers_equations(name: str) -> None:
    rng = np.random.default_rng(11)
    n, dt = 400, 1e-4
    # pose ~1 µm / 30 µrad, velocities ~1e3 /s and accelerations ~1e3 /s² of that
    per_axis = np.array([1e-6, 30e-6, 30e-6])
    scale = per_axis[None, None, :] * np.array([1.0, 1e3, 1.0, 1e3, 1e3])[None, :, None]
    inputs = rng.normal(size=(n, 5, 3)) * scale
    sat = rng.random(n) < 0.2
    expected = _paper_law(name, dt, inputs, sat)
    ctrl = make_controller(name, dt=dt)
    got = np.empty_like(expected)
    for i in range(n):
        got[i] = ctrl(*inputs[i])
        ctrl.observe(got[i], bool(sat[i]))
    # same equations, a different order of rounding (the packed m λi/λd, the series tanh):
    # a few ulp of the largest term, which the integral (n samples) carries on
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: PIDGains(ki=-1.0), r"gain ki=-1\.0 must be finite and > 0"),
        (lambda: PIDGains(kp=float("nan")), r"gain kp=nan must be finite and >= 0"),
        (lambda: SMCGains(lambda_d=0.0), r"gain lambda_d=0\.0 must be finite and > 0"),
        (lambda: SMCNDOGains(l=(1.0, 2.0)), r"gain l=\(1\.0, 2\.0\)"),
        (lambda: SMCNDOGains(a2=-0.6), r"gain a2=-0\.6 must be finite and > 0"),
        (lambda: make_controller("lqr"), r"unknown controller 'lqr'"),
        (lambda: SMC(PIDGains()), r"SMC needs SMCGains"),
        (lambda: make_controller("pid", {"kq": 1}), r"unknown PIDGains gain"),
    ],
)
def test_bad_gains_raise(factory, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        factory()


def test_batch_matches_single_runs() -> None:
    ref = make_reference("spiral", duration=2.0)
    gains = [SMCNDOGains(), SMCNDOGains(a1=2.0), SMCNDOGains(l=80.0)]
    params = [StageParams(), StageParams().randomize(1), StageParams().randomize(2)]
    seeds = [3, 4, 5]
    batch = simulate_batch(ref, [SMCNDO(g) for g in gains], params, seeds)
    for i in range(3):
        single = simulate(ref, SMCNDO(gains[i]), params[i], seed=seeds[i])
        for f in dataclasses.fields(batch):  # the same loop, the same sums: bit for bit
            if f.name != "diverged":
                assert np.array_equal(getattr(batch, f.name)[i], getattr(single.metrics, f.name))
    # a numpy array of seeds is a batch of seeds like a list
    by_array = simulate_batch(ref, SMCNDO(gains[0]), params[0], seeds=np.arange(3, 6))
    by_list = simulate_batch(ref, SMCNDO(gains[0]), params[0], seeds=[3, 4, 5])
    assert np.array_equal(by_array.rmse_true, by_list.rmse_true)


def test_paper_ordering_on_star_logo_spiral() -> None:
    """Default plant, Table 2 gains: stable loops and PID > SMC > SMC-NDO on all 9 pairs."""
    p = StageParams()
    for ref_name in EVALUATION_NAMES:
        ref = make_reference(ref_name)
        rmse = {}
        for name in CTRLS:
            r = simulate(ref, make_controller(name), p, seed=0)
            assert not r.diverged, (ref_name, name)
            assert r.metrics.saturation_count == 0 and r.metrics.probe_out_count == 0
            # (how large the errors are against the paper's is the benchmark's check)
            rmse[name] = r.metrics.rmse_measured
        assert np.all(rmse["pid"] > rmse["smc"]), (ref_name, rmse)
        assert np.all(rmse["smc"] > rmse["smc_ndo"]), (ref_name, rmse)


@pytest.mark.parametrize("name", ["pid", "smc", "smc_ndo", "none"])
def test_simulate_metrics_equal_tracking_metrics_of_recorded_arrays(name: str) -> None:
    # simulate() takes its metrics from the compiled loop's accumulators; they must be
    # exactly the numbers tracking_metrics computes from the recorded arrays.
    ref = make_reference("star", duration=0.3)
    res = simulate(ref, make_controller(name), StageParams(), seed=5)
    assert not res.diverged
    tm = tracking_metrics(ref.pos, res.q_meas, res.q_true, res.effort, res.flags,
                          ref.metric_start)
    for f in dataclasses.fields(tm):
        assert np.array_equal(getattr(res.metrics, f.name), getattr(tm, f.name)), f.name


@pytest.mark.parametrize("name", ["pid", "smc", "smc_ndo", "none"])
def test_batch_in_short_chunks_equals_single_runs(name: str) -> None:
    # Short chunks of a batch take the sample-by-sample path of the kernel; every
    # member must still match its single run bit for bit.
    from baselines import LoopBatch
    from ztt_env.loop import kernels as K
    from ztt_env.plant.api import resolve_seeds

    ref = make_reference("star", duration=0.05)
    ctrl = make_controller(name)
    n, seeds = 3, [4, 5, 6]
    batch = LoopBatch([StageParams()] * n, [ctrl] * n, resolve_seeds(seeds, n))
    pos, vel, acc = (np.ascontiguousarray(a[None]) for a in (ref.pos, ref.vel, ref.acc))
    k = np.zeros(n, dtype=np.int64)
    q = []
    for chunk in [1, 2, 3] * (ref.n_steps // 6):
        assert K.use_phased(n, chunk)
        batch.run(pos, vel, acc, np.zeros(n, dtype=np.int64), k, chunk,
                  np.zeros((n, 0, 3)), np.full(n, ref.metric_start, dtype=np.int64))
        k += chunk
        q.append(batch.st.q_meas.copy())
    for i, s in enumerate(seeds):
        single = simulate(ref, ctrl, StageParams(), seed=s)
        assert np.array_equal(batch.st.x[i], single.q_true[int(k[i])])
        assert np.array_equal(q[-1][i], single.q_meas[int(k[i])])


def test_phased_path_equals_serial_path_in_every_case() -> None:
    """Both kernel paths on one batch, chunk by chunk, compared bit for bit.

    Every controller kind (and two plants each), two with a linear residual law,
    a residual per sample on some
    chunks and held on others, an unknown disturbance per sample, the records,
    and a guard tight enough that some members diverge mid-run while the
    others go on.
    """
    from baselines import LinearResidual, LoopBatch
    from ztt_env.loop import kernels as K
    from ztt_env.plant.api import resolve_seeds

    amp = 0.01 * np.array([12e-6, 370e-6, 220e-6])  # a fast, small star
    ref = make_reference("star", duration=0.1, lead_in=0.05, dwell=0.0, amplitude=amp)
    names = ["pid", "smc", "smc_ndo", "none"] * 2
    ctrls = [make_controller(c) for c in names]
    # and two bases with a compiled linear residual law (members 8 and 9)
    lin_w = np.random.default_rng(3).normal(0.0, 0.05, (2, 3, 7))
    ctrls += [LinearResidual(make_controller(c), w, (0.3, 20.0, 0.8), (20, 40), squash=sq)
              for c, w, sq in zip(("smc_ndo", "smc"), lin_w, ("tanh", "clip"), strict=True)]
    n, total = len(ctrls), ref.n_steps
    params = ([StageParams()] * 4 + [StageParams().randomize(i) for i in range(4)]
              + [StageParams().randomize(9)] * 2)
    rng = np.random.default_rng(0)
    residual = rng.normal(0.0, 0.01, (n, total, 3))
    disturbance = rng.normal(0.0, 0.01, (n, total, 3))
    guard = 3e-6  # PID's and no control's errors pass 3.5 µrad here, the SMCs' stay below 2.8
    pos, vel, acc = (np.ascontiguousarray(a[None]) for a in (ref.pos, ref.vel, ref.acc))
    paths = {"serial": "closed_loop_serial", "phased": "closed_loop_phased"}
    batches = {key: LoopBatch(params, ctrls, resolve_seeds(np.arange(n), n)) for key in paths}
    zeros = np.zeros(n, dtype=np.int64)
    ms = np.full(n, ref.metric_start, dtype=np.int64)
    k, step = 0, 0
    while k < total:
        chunk = min(1 + step % 3, total - k)
        res = residual[:, k:k + chunk] if step % 2 else residual[:, k:k + 1]  # per sample / held
        out = {}
        for key, path in paths.items():
            b = batches[key]
            rec = [np.zeros((n, chunk, 3)) for _ in range(4)]
            flags, dhat = np.zeros((n, chunk), dtype=np.int8), np.zeros((n, chunk, 3))
            for mod, idx in b.groups:  # each law's loop on its members
                getattr(mod, path)(idx, b.pp, b.st, b.cp, b.cs, pos, vel, acc, zeros,
                                   np.full(n, k), chunk, np.ascontiguousarray(res),
                                   np.ascontiguousarray(disturbance[:, k:k + chunk]), ms, guard,
                                   b.acc, *rec, flags, dhat)
            out[key] = [*rec, flags, dhat, b.acc, b.cs, *b.st]
        for a, b in zip(out["serial"], out["phased"], strict=True):
            assert np.array_equal(a, b)
        k += chunk
        step += 1
    div = batches["phased"].acc[:, K.A_DIVERGED] != 0.0
    assert div.any() and not div.all(), div
    assert div[[0, 3, 4, 7]].all() and not div[[1, 2, 5, 6]].any()


def test_switching_tanh_matches_libm_and_the_exact_value() -> None:
    """The compiled switching ``tanh`` (a series below 0.1, libm above) is libm's ``tanh``
    to 2 ulp on both sides of the switch, odd, saturating, and within 0.51 ulp of the
    exact value where it uses the series."""
    import math

    from ztt_env.loop.kernels import TANH_SERIES_MAX, tanh

    rng = np.random.default_rng(7)
    xs = np.concatenate([np.geomspace(1e-300, 50.0, 4000), rng.uniform(-0.2, 0.2, 4000),
                         [TANH_SERIES_MAX, np.nextafter(TANH_SERIES_MAX, 0.0), 0.0]])
    xs = np.concatenate([xs, -xs])
    ours = np.array([tanh(float(x)) for x in xs])
    ref = np.tanh(xs)
    assert np.all(np.abs(ours - ref) <= 2 * np.spacing(np.abs(ref)))
    assert np.array_equal(ours[: xs.size // 2], -ours[xs.size // 2:])
    assert tanh(50.0) == 1.0 and tanh(0.0) == 0.0 and math.isnan(tanh(float("nan")))
    assert math.copysign(1.0, tanh(-0.0)) == -1.0
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.prec = 120
    small = rng.uniform(-TANH_SERIES_MAX, TANH_SERIES_MAX, 3000)
    for x in small:
        exact = mpmath.tanh(mpmath.mpf(float(x)))
        ulp = np.spacing(abs(float(exact)))
        assert abs(float(mpmath.mpf(tanh(float(x))) - exact)) <= 0.51 * ulp
