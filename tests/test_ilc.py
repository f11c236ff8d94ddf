"""Iterative learning control (baselines.ilc): the Q-filter, convergence against the
theory on known linear plants, the ideal-plant check and the protocol's seeds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal

from baselines import make_controller, simulate
from baselines.ilc import (
    TEST_SEEDS,
    ClosedLoopModel,
    ILCDesign,
    evaluate_ilc,
    identify_closed_loop,
    learn_and_evaluate,
    learn_ilc,
    learning_filter,
    learning_runs,
    offset_reference,
    q_filter,
    q_response,
)
from ztt_env import StageParams
from ztt_env.calibration import calibrated_reference
from ztt_env.protocol import BANDS_WITH_MOVES, MOVES_BAND, random_references, test_plants
from ztt_env.references import Reference, make_reference

DT = 1e-4


def test_q_filter_is_scipys_zero_phase_filtfilt() -> None:
    """Q is sosfiltfilt's forward-backward Butterworth: same output, real response, no lag."""
    rng = np.random.default_rng(1)
    n, bw = 6000, 300.0
    x = np.zeros(n)
    x[1000:5000] = rng.standard_normal(4000)  # at rest at both ends: no edge conditions
    sos = signal.butter(2, bw, fs=1.0 / DT, output="sos")
    ref = signal.sosfiltfilt(sos, x, padtype=None)
    got = q_filter(x, DT, bw, order=2)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * np.max(np.abs(ref)))
    # the response is |B|^2 of scipy's filter: real, in [0, 1], 1/2 at the cut-off
    f = np.array([0.0, 10.0, bw, 2000.0])
    _, h = signal.sosfreqz(sos, worN=f, fs=1.0 / DT)
    np.testing.assert_allclose(q_response(f, DT, bw, 2), np.abs(h) ** 2, rtol=1e-12)
    assert q_response(np.array([bw]), DT, bw, 2)[0] == pytest.approx(0.5, rel=1e-9)
    # zero phase: a sine comes out in phase, scaled by Q(f) (no cosine component)
    t = np.arange(20000) * DT
    f0 = 150.0
    s = np.sin(2 * np.pi * f0 * t) * signal.windows.tukey(len(t), 0.2)
    y = q_filter(s, DT, bw)[5000:15000]
    tt = t[5000:15000]
    a_sin = 2 * np.mean(y * np.sin(2 * np.pi * f0 * tt))
    a_cos = 2 * np.mean(y * np.cos(2 * np.pi * f0 * tt))
    assert a_sin == pytest.approx(q_response(np.array([f0]), DT, bw)[0], rel=1e-3)
    assert abs(a_cos) < 1e-6


def test_offset_reference_derivatives_are_central_differences() -> None:
    n = 200
    zero = Reference("zero", DT, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), 10)
    t = zero.t[:, None]
    c = np.array([1e-3, 1e-1, -1e-1])
    f = c * t ** 2
    shaped = offset_reference(zero, f)
    np.testing.assert_array_equal(shaped.pos, f)
    assert shaped.metric_start == 10 and shaped.name == "zero+ilc"
    inner = slice(1, -1)  # zero outside the series: the end samples see the step to 0
    np.testing.assert_allclose(shaped.vel[inner], (2 * c * t)[inner], rtol=1e-9)
    np.testing.assert_allclose(shaped.acc[inner], np.broadcast_to(2 * c, f.shape)[inner],
                               rtol=1e-6)


def _synthetic_model(n: int, design: ILCDesign, rng: np.random.Generator
                     ) -> tuple[ClosedLoopModel, np.ndarray]:
    """A known 3 x 6 linear loop (coupled, resonant) and its FIR, in the model's layout."""
    nlag = design.fir_noncausal + design.fir_length + 1
    lags = np.arange(nlag) - design.fir_noncausal
    fir = np.zeros((nlag, 3, 6))
    k = np.clip(lags, 0, None)
    causal = lags >= 1
    for ax in range(3):
        # reference path: a one-sample-late first-order loop with static gain 1
        a = 0.6 + 0.1 * ax
        fir[causal, ax, ax] = (1 - a) * a ** (k[causal] - 1)
        # effort path: a damped resonance with zero static gain (integral action)
        w, z = 2 * np.pi * (100 + 40 * ax) * DT, 0.05
        imp = np.where(causal, np.exp(-z * w * k) * np.sin(w * k), 0.0)
        imp[causal] -= imp[causal].mean()
        fir[:, ax, 3 + ax] = 0.2 * imp
    d = np.asarray(design.scale)
    fir[:, 0, 1] = 0.1 * fir[:, 1, 1] * d[0] / d[1]  # 10 % coupling in scaled units
    fir[:, 2, 0] = -0.1 * fir[:, 0, 0] * d[2] / d[0]
    e0 = q_filter(rng.standard_normal((n, 3)), DT, 50.0) * signal.windows.tukey(n, 0.3)[:, None]
    e0 = e0 / np.sqrt(np.mean(e0 ** 2, axis=0)) * 1e-3 * d
    scale_in = np.concatenate([np.ones(3), 1.0 / np.asarray(StageParams().dc_gain)])
    model = ClosedLoopModel(np.stack([fir, fir]), design.fir_noncausal, design.paths, scale_in,
                            np.stack([e0, e0]), DT, ())
    return model, fir


def _convolve(fir: np.ndarray, lag0: int, x: np.ndarray) -> np.ndarray:
    n = x.shape[0]
    y = np.zeros((n, fir.shape[1]))
    for i in range(fir.shape[2]):
        for k in range(fir.shape[1]):
            y[:, k] += signal.convolve(x[:, i], fir[:, k, i])[lag0:lag0 + n]
    return y


def test_monotone_convergence_on_a_known_linear_plant() -> None:
    """On a known coupled linear loop the trial-to-trial error contracts as the bound says."""
    design = ILCDesign(fir_length=256, fir_noncausal=4, trials=10)
    n = 6000
    model, fir = _synthetic_model(n, design, np.random.default_rng(3))
    filt = learning_filter(model, design)
    assert filt.bound < 1.0 and filt.bound_crossval < 1.0
    assert filt.rate == pytest.approx(1.0 - design.gain, abs=0.02)
    assert filt.paths_used[0] & 1  # at DC only the reference path can act (effort: gain 0)
    assert np.all(filt.prior == 0.0)  # an exact, trusted model needs no prior
    e0 = model.base_errors[0]
    # the pose-equivalent inputs of the model are SI inputs over input_scale
    x = np.zeros((n, 6))
    errors = []
    for _ in range(design.trials + 1):
        e = e0 - _convolve(fir, model.lag0, x / model.input_scale)
        errors.append(e)
        x = filt.update(x, e)
    d = np.asarray(design.scale)
    norms = [np.linalg.norm((e - errors[-1]) / d) for e in errors[:-1]]
    steps = np.array(norms[1:]) / np.array(norms[:-1])
    assert np.all(steps <= filt.bound + 0.02), (steps, filt.bound)
    rms = np.array([np.sqrt(np.mean(e ** 2, axis=0)) for e in errors])
    assert np.all(rms[1:] < rms[:-1])  # every axis, every trial
    assert np.all(rms[-1] < 0.01 * rms[0])


@pytest.fixture(scope="module")
def paper_smc_ndo():
    return make_controller("smc_ndo")


def test_ideal_plant_logo_x20_below_one_percent_in_ten_trials(paper_smc_ndo) -> None:
    """The acceptance check of the algorithm against its own theory (docs/ilc.md)."""
    ref = calibrated_reference("logo", speed=20)
    res = learn_ilc(ref, paper_smc_ndo, StageParams.ideal())
    assert res.design.trials == 10 and not res.diverged.any()
    ratio = res.rmse_true[-1] / res.rmse_true[0]
    assert np.all(ratio < 0.01), ratio
    assert np.all(res.rmse_true[1:] < res.rmse_true[:-1])  # monotone on every axis
    assert res.filter.bound < 0.55 and res.filter.bound_crossval < 0.8


def test_default_plant_short_curve_monotone_and_better(paper_smc_ndo) -> None:
    """With noise and hysteresis: every trial within 1.05 of the previous, better than the base."""
    ref = random_references("validation", [10_500], duration=0.8, **MOVES_BAND.options())[0]
    res = learn_ilc(ref, paper_smc_ndo, StageParams(), design=ILCDesign(trials=4))
    assert np.all(res.step_ratios() <= 1.05)
    ev = evaluate_ilc(res, paper_smc_ndo, StageParams(), seeds=(90_000, 90_001))
    assert np.all(ev.ratio_true < 1.0) and ev.ratio_true.mean() < 0.5


def test_evaluation_of_a_zero_feedforward_is_the_base(paper_smc_ndo) -> None:
    ref = make_reference("random", seed=10_501, duration=0.5)
    design = ILCDesign(trials=1, identification_repeats=2, fir_length=512)
    res = learn_ilc(ref, paper_smc_ndo, StageParams(), design=design)
    zero = dataclasses.replace(res, inputs=np.zeros_like(res.inputs))
    ev = evaluate_ilc(zero, paper_smc_ndo, StageParams(), seeds=(7, 8))
    np.testing.assert_array_equal(ev.rmse_true, ev.base_rmse_true)
    np.testing.assert_array_equal(ev.rmse_measured, ev.base_rmse_measured)
    one = simulate(ref, paper_smc_ndo, StageParams(), seed=7).metrics.rmse_true
    np.testing.assert_array_equal(ev.base_rmse_true[0], one)


def test_test_seeds_are_never_learned_on(paper_smc_ndo) -> None:
    ref = make_reference("random", seed=10_502, duration=0.3)
    design = ILCDesign(trials=1, identification_repeats=2, fir_length=256)
    with pytest.raises(ValueError, match="test noise seeds"):
        learn_ilc(ref, paper_smc_ndo, StageParams(), design=design, seeds=[100, 3])
    with pytest.raises(ValueError, match="test noise seeds"):
        identify_closed_loop(ref, paper_smc_ndo, StageParams(), design=design,
                             seeds=list(range(0, 40)))
    assert list(TEST_SEEDS) == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("bad", [{"gain": 0.0}, {"gain": 1.5}, {"trials": 0},
                                 {"paths": ("effort", "reference")}, {"paths": ()},
                                 {"identification_repeats": 1}, {"excitation_rms": (1, 2)},
                                 {"trust_full": 1.0}, {"mimo": "yes"}])
def test_design_rejects_bad_values(bad) -> None:
    with pytest.raises(ValueError):
        ILCDesign(**bad)


def test_design_round_trips_through_a_dict() -> None:
    d = ILCDesign(gain=0.3, paths=("reference",))
    assert ILCDesign(**d.to_dict()) == d
    assert d.replace(gain=0.5).gain == 0.5 and d.n_inputs == 3


_SMALL = ILCDesign(identification_repeats=2, fir_length=256, fir_noncausal=16)


def test_learn_and_evaluate_on_one_plant_is_learn_ilc_then_evaluate_ilc(paper_smc_ndo) -> None:
    """The batched path runs what the one-plant path runs: same trials, same evaluation."""
    ref = random_references("validation", [10_510], duration=0.6, **MOVES_BAND.options())[0]
    nominal = StageParams()
    quiet = nominal.replace(sensor_noise=False, quantization=False)
    design = _SMALL.replace(trials=3)
    seeds = np.tile(np.arange(70_000, 70_004), (4, 1))
    got = learn_and_evaluate(ref, paper_smc_ndo, [nominal, nominal, nominal, quiet], [0, 1, 2, 0],
                             trials=3, training_seeds=seeds, design=design)
    one = learn_ilc(ref, paper_smc_ndo, nominal, design=design, seeds=range(70_000, 70_004))
    ev = evaluate_ilc(one, paper_smc_ndo, nominal, seeds=(0, 1, 2))
    np.testing.assert_array_equal(got.learned_on, [0, 0, 0, 0])  # one learning, 4 runs
    np.testing.assert_array_equal(got.kept_trial, [3, 3, 3, 3])
    for k in range(4):  # chunked batch vs one run: the same loop, summed in another order
        np.testing.assert_allclose(got.trial_rmse_measured[k], one.rmse_measured, rtol=1e-9)
    np.testing.assert_allclose(got.rmse_true[:3], ev.rmse_true, rtol=1e-9)
    np.testing.assert_allclose(got.rmse_measured[:3], ev.rmse_measured, rtol=1e-9)
    quiet_run = evaluate_ilc(one, paper_smc_ndo, quiet, seeds=(0,))
    np.testing.assert_allclose(got.rmse_true[3], quiet_run.rmse_true[0], rtol=1e-9)
    assert got.simulated_runs == 26 + 4 + 4 and not got.diverged.any()


def test_each_test_plant_learns_and_stops_on_its_own_measured_error(paper_smc_ndo) -> None:
    """Per plant: learning stops at the first measured step above the limit, keeping the best
    trial by measured score; a plant that never stops keeps its last trial."""
    # the very slow band: the measured error is mostly the sensor's, so with a limit of 1.0
    # a plant stops at its first measured step up (with these seeds: three of the four)
    ref = random_references("validation", [10_511], duration=0.6,
                            **BANDS_WITH_MOVES[0].options())[0]
    plants = [StageParams(), *test_plants(seeds=[1000, 1001, 1002])]
    trials, limit = 4, 1.0
    seeds = 7_000_000 + np.arange(len(plants) * (trials + 1)).reshape(len(plants), trials + 1)
    res = learn_and_evaluate(ref, paper_smc_ndo, plants, [0] * len(plants), trials=trials,
                             training_seeds=seeds, design=_SMALL, step_limit=limit)
    np.testing.assert_array_equal(res.learned_on, np.arange(len(plants)))
    tr = res.trial_rmse_measured
    for k in range(len(plants)):
        score = np.mean(tr[k] / tr[k, 0], axis=1)
        run = res.trials_run[k]
        if run == trials:
            assert res.kept_trial[k] == trials and np.all(score[1:] <= limit * score[:-1])
        else:  # stopped at trial run + 1: kept the best by measured score up to trial run
            assert score[run + 1] > limit * score[run]
            assert res.kept_trial[k] == int(np.argmin(score[:run + 1]))
            assert np.all(np.isnan(tr[k, run + 2:]))
    assert np.any(res.trials_run < trials)
    assert np.all(res.rmse_true < 2.0 * tr[:, 0])  # sanity: nothing blew up


def test_learning_runs_pair_noise_free_copies_with_their_plant() -> None:
    a, b = test_plants(seeds=[1000, 1001])
    q = StageParams.ideal()
    plants = [a, a, b, b.replace(sensor_noise=False, quantization=False), q,
              a.replace(sensor_noise=False, quantization=False)]
    np.testing.assert_array_equal(learning_runs(plants), [0, 0, 2, 2, 4, 0])


@pytest.mark.parametrize("kwargs, name", [
    ({"training_seeds": np.zeros((2, 3), dtype=np.int64) + 100}, "training_seeds"),
    ({"training_seeds": np.array([[100, 101, 2], [103, 104, 105]])}, "training_seeds"),
    ({"training_seeds": np.array([[100, 101], [7, 103]])}, "training_seeds"),
    ({"training_seeds": np.array([[100, 101], [102, 103]]), "step_limit": 0.9}, "step_limit"),
    ({"training_seeds": np.array([[100, 101], [102, 103]]), "trials": 0}, "trials"),
])
def test_learn_and_evaluate_rejects_bad_input_in_one_line(paper_smc_ndo, kwargs, name) -> None:
    ref = make_reference("random", seed=10_503, duration=0.3)
    kw = {"trials": 1, **kwargs}
    with pytest.raises(ValueError, match=name) as exc:
        learn_and_evaluate(ref, paper_smc_ndo, [StageParams()] * 2, [0, 7], design=_SMALL, **kw)
    assert "\n" not in str(exc.value)
