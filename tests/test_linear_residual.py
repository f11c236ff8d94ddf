"""The compiled linear residual law against a plain numpy implementation, sample for sample."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import LinearResidual, make_controller, simulate, simulate_batch
from ztt_env.envs import ZTTStageVectorEnv
from ztt_env.loop import LoopBatch
from ztt_env.loop import kernels as K
from ztt_env.loop.features import EFFORT_SCALE, ERROR_SCALE, LOOKAHEAD_SCALE, VEL_SCALE
from ztt_env.params import StageParams
from ztt_env.plant.api import resolve_seeds, simulate_open_loop
from ztt_env.plant.packing import allocation_matrix, stroke_rho
from ztt_env.references import make_reference

LOOKAHEAD = (50, 100, 200)


def _law(base: str = "smc_ndo", squash: str = "tanh", size: float = 1.0,
         hysteresis: bool = False) -> LinearResidual:
    rng = np.random.default_rng(1)
    w = size * rng.normal(0.0, 0.3, (3, 5 + len(LOOKAHEAD)))
    w[:, :4] *= 0.05  # the fed-back entries: small enough that the loop stays stable
    hw = rng.normal(0.0, 3.0, (3, 2)) if hysteresis else None
    return LinearResidual(make_controller(base), w, scale=(0.5, 20.0, 2.0),
                          lookahead=LOOKAHEAD, squash=squash, hysteresis=hw)


def _numpy_hysteresis(pos: np.ndarray, cutoff: np.ndarray, dt: float = 1e-4) -> np.ndarray:
    """The nominal inverse-hysteresis feed-forward of docs (baselines.linear_residual and
    baselines.linear_kernels.hysteresis_features) in numpy: (T, 6), ``f − f̄`` then ``f̄`` per
    axis."""
    p = StageParams()
    a_mat, rho, g0 = allocation_matrix(p), stroke_rho(p), np.asarray(p.dc_gain)
    h, v_prev, lp = np.zeros(3), np.zeros(3), np.zeros(3)
    c = 1.0 - np.exp(-cutoff * dt)
    out = np.empty((pos.shape[0], 6))
    for k in range(pos.shape[0]):
        u = pos[k] / g0  # the nominal effort of the reference
        v = rho * (a_mat @ u) + h  # the inverse's voltage, relative to the bias
        f = np.linalg.solve(a_mat, v) - u
        v = np.clip(v, p.v_min - p.v_bias, p.v_max - p.v_bias)
        dv = v - v_prev
        h = h + p.bw_alpha * dv - p.bw_beta * np.abs(dv) * h - p.bw_gamma * dv * np.abs(h)
        v_prev = v
        lp = lp + c * (f - lp)
        out[k] = np.concatenate([f - lp, lp])
    return out


def _numpy_residual(law: LinearResidual, q: np.ndarray, v: np.ndarray, ub: np.ndarray,
                    dh: np.ndarray, pos: np.ndarray, k: int,
                    hyst: np.ndarray | None = None) -> np.ndarray:
    """The law of docs (baselines.linear_residual) written out in numpy, one sample."""
    n = pos.shape[0]
    la = np.stack([(pos[min(k + t, n - 1)] - pos[k]) / LOOKAHEAD_SCALE for t in law.lookahead],
                  axis=-1)  # (3, n_la)
    x = np.concatenate([np.stack([(q - pos[k]) / ERROR_SCALE, v / VEL_SCALE, ub / EFFORT_SCALE,
                                  dh / EFFORT_SCALE, np.ones(3)], axis=-1), la], axis=-1)
    z = np.sum(law.weights * x, axis=-1)
    if hyst is not None:
        z += (law.hysteresis[:, 0] * hyst[k, :3] + law.hysteresis[:, 1] * hyst[k, 3:]) \
            / EFFORT_SCALE
    a = np.tanh(z) if law.squash == "tanh" else np.clip(z, -1.0, 1.0)
    return law.scale * a


@pytest.mark.parametrize(("base", "squash", "hysteresis"),
                         [("smc_ndo", "tanh", False), ("pid", "clip", False),
                          ("smc_ndo", "tanh", True), ("pid", "clip", True)])
def test_compiled_law_is_the_numpy_law_sample_for_sample(base: str, squash: str,
                                                         hysteresis: bool) -> None:
    """The base alone stepped one sample at a time, with the residual of the numpy law added
    as an external effort, gives the run of ``simulate`` with the compiled law. The plant is
    the default one (hysteresis, coupling) without sensor noise and ADC, so that the two
    roundings of the same law (weights divided by the scales or not) stay at rounding size
    instead of being amplified by the quantiser."""
    law = _law(base, squash, hysteresis=hysteresis)
    ref = make_reference("star", duration=0.15)
    hyst = _numpy_hysteresis(ref.pos, law.hysteresis_cutoff) if hysteresis else None
    plant = StageParams().replace(sensor_noise=False, quantization=False)
    want = simulate(ref, law, plant, seed=0)
    assert not want.diverged
    batch = LoopBatch([plant], [law.base], resolve_seeds(0, 1))
    pos, vel, acc = (np.ascontiguousarray(a[None]) for a in (ref.pos, ref.vel, ref.acc))
    zero = np.zeros(1, dtype=np.int64)
    q_true = np.empty((ref.n_steps, 3))
    added = np.empty((ref.n_steps, 3))
    for k in range(ref.n_steps):
        q_true[k] = batch.st.x[0, :3]
        cs = batch.cs[0]
        r = _numpy_residual(law, batch.st.q_meas[0], batch.st.vel[0],
                            cs[K.S_UBASE:K.S_UBASE + 3], cs[K.S_DHAT:K.S_DHAT + 3], ref.pos, k,
                            hyst)
        added[k] = r
        batch.run(pos, vel, acc, zero, np.array([k]), 1, r[None, None, :],
                  np.array([ref.metric_start]))
    assert np.abs(added).max() > 0.05 * law.scale.min()  # the law is doing something
    scale = np.abs(ref.pos).max(axis=0)
    worst = np.max(np.abs(want.q_true - q_true) / scale)
    assert worst < 1e-9, worst
    base_run = simulate(ref, law.base, plant, seed=0)
    assert np.abs(base_run.q_true - want.q_true).max() > 1e3 * 1e-9 * scale.max()


def test_zero_weights_are_the_base_bit_for_bit() -> None:
    ref = make_reference("logo", duration=0.2)
    base = make_controller("smc_ndo")
    law = LinearResidual(base, np.zeros((3, 5 + len(LOOKAHEAD))), 1.0, LOOKAHEAD)
    a, b = simulate(ref, law, seed=3), simulate(ref, base, seed=3)
    assert np.array_equal(a.q_true, b.q_true) and np.array_equal(a.q_meas, b.q_meas)


def test_hysteresis_features_are_the_numpy_ones() -> None:
    """The compiled feature series is the formula written out in numpy, on a reference
    whose voltages reverse many times (sines of 10-60 Hz)."""
    law = _law(hysteresis=True)
    ref = make_reference("random", seed=1, duration=0.3, min_freq=10.0, max_freq=60.0)
    got = law.hysteresis_series(ref.pos)
    want = _numpy_hysteresis(ref.pos, law.hysteresis_cutoff)
    assert np.abs(want[:, :3]).max(axis=0).min() > 0.01  # every axis has some of each
    assert np.abs(want[:, 3:]).max(axis=0).min() > 0.01
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_hysteresis_feedforward_cancels_the_plants_bouc_wen_open_loop() -> None:
    """Physics: ``r / G0 + f`` applied open loop to the nominal plant (its own Bouc–Wen,
    no coupling, noise or ADC) puts it at ``r``, where ``r / G0`` alone leaves the
    hysteresis loop's error. The reference is slow (below 1 Hz against the first mode at
    113 Hz), so the quasi-static inverse applies; what is left is the modes' dynamic error
    and the inverse's one-sample lag, measured at 1.9e-4 to 5.2e-4 of the reference's RMS
    against 0.15 to 0.17 without the feed-forward; the bound is 4x the largest."""
    plant = StageParams().replace(sensor_noise=False, quantization=False, cross_coupling=False)
    ref = make_reference("random", seed=3, duration=4.0, max_freq=0.8)
    law = _law(hysteresis=True)
    hf = law.hysteresis_series(ref.pos)
    f = hf[:, :3] + hf[:, 3:]
    u = ref.pos / np.asarray(plant.dc_gain)
    w = slice(ref.metric_start, None)
    size = np.sqrt(np.mean(ref.pos[w] ** 2, axis=0))

    def rel(effort: np.ndarray) -> np.ndarray:
        q = simulate_open_loop(effort, plant).q_true.reshape(-1, 3)
        return np.sqrt(np.mean((q - ref.pos)[w] ** 2, axis=0)) / size

    without, with_ff = rel(u), rel(u + f)
    assert np.all(without > 0.05), without  # the hysteresis is there to cancel
    assert np.all(with_ff < 2e-3), with_ff


def test_batch_env_and_single_run_agree() -> None:
    """``simulate_batch`` (serial kernel) and the vector env at the plant rate with zero
    actions (phased kernel) run the law as ``simulate`` does, with sensor noise."""
    law = _law(hysteresis=True)
    ref = make_reference("spiral", duration=0.12)
    plants = [StageParams(), StageParams().randomize(1001)]
    single = [simulate(ref, law, p, seed=s) for p, s in zip(plants, (2, 5), strict=True)]
    batch = simulate_batch(ref, law, plants, seeds=[2, 5])
    for i, r in enumerate(single):
        np.testing.assert_array_equal(batch.rmse_true[i], r.metrics.rmse_true)
    env = ZTTStageVectorEnv(2, reference=ref, base_controller=law, control_decimation=1)
    env.reset(seed=0, options={"plant_params": plants})
    for i, s in enumerate((2, 5)):
        env.task.batch.reset_one(i, seed_state=resolve_seeds(s, 1)[0])
    n = 400
    for _ in range(n):
        env.step(np.zeros((2, 3), np.float32))
    for i, r in enumerate(single):
        assert np.array_equal(env.task.batch.st.x[i], r.q_true[n])


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"weights": np.zeros((3, 4))}, r"weights of shape \(3, 4\) must be \(3, 8\)"),
    ({"lookahead": (0, 10, 20)}, r"lookahead=\(0, 10, 20\) must be at most 8 offsets >= 1"),
    ({"squash": "relu"}, r"unknown squash 'relu'; allowed: tanh, clip"),
    ({"scale": -1.0}, r"scale"),
])
def test_bad_arguments_say_what_is_allowed(kwargs: dict, match: str) -> None:
    args = {"base": make_controller("pid"), "weights": np.zeros((3, 8)), "scale": 1.0,
            "lookahead": LOOKAHEAD, **kwargs}
    with pytest.raises(ValueError, match=match):
        LinearResidual(**args)
