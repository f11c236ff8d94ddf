"""The docs/model.md §7 evaluation protocol: splits that cannot leak into each other."""

import numpy as np
import pytest

from ztt_env import StageParams
from ztt_env import protocol as P
from ztt_env.calibration import calibrated_reference, default_calibration
from ztt_env.references import reference_content


def test_splits_are_disjoint_and_as_documented():
    assert set(P.TRAIN_REFERENCE_SEEDS).isdisjoint(P.VALIDATION_REFERENCE_SEEDS)
    assert min(P.TRAIN_REFERENCE_SEEDS) == 0 and max(P.TRAIN_REFERENCE_SEEDS) == 9_999
    assert min(P.VALIDATION_REFERENCE_SEEDS) == 10_000
    assert max(P.VALIDATION_REFERENCE_SEEDS) == 19_999
    assert len(P.TEST_PLANT_SEEDS) == 20 and len(P.TEST_NOISE_SEEDS) == 5
    assert set(P.TEST_REFERENCES) == {"star", "logo", "spiral"}
    assert P.TEST_SPEEDS == (1.0, 5.0, 20.0, 50.0)


@pytest.mark.parametrize("split", ["train", "validation"])
def test_reference_seeds_in_range_distinct_and_reproducible(split):
    s = P.reference_seeds(split, 200, seed=3)
    r = P.SPLITS[split]
    assert s.shape == (200,) and len(set(s.tolist())) == 200
    assert s.min() >= r.start and s.max() < r.stop
    np.testing.assert_array_equal(s, P.reference_seeds(split, 200, seed=3))
    assert not np.array_equal(s, P.reference_seeds(split, 200, seed=4))


def test_random_references_refuse_a_seed_of_the_other_split():
    with pytest.raises(ValueError, match=r"not a train reference seed; allowed \[0, 10000\)"):
        P.random_references("train", [10_000])
    with pytest.raises(ValueError, match="not a validation reference seed"):
        P.random_references("validation", [5])
    with pytest.raises(ValueError, match="unknown split 'test'"):
        P.reference_seeds("test", 3)
    with pytest.raises(ValueError, match=r"n=0 must be an integer in \[1, 10000\]"):
        P.reference_seeds("train", 0)


def test_random_references_have_equal_lengths_and_differ():
    refs = P.random_references("train", [1, 2, 3], duration=0.5)
    assert len({r.n_steps for r in refs}) == 1
    # 0.5 s path + 0.5 s lead-in + 0.2 s dwell at 10 kHz, sampled with both end points
    assert refs[0].n_steps == round((0.5 + 0.5 + 0.2) / 1e-4) + 1  # both end points
    assert not np.allclose(refs[0].pos, refs[1].pos)
    assert all(r.info["seed"] == s for r, s in zip(refs, [1, 2, 3], strict=True))


def test_training_plants_are_nominal_then_randomised_and_never_a_test_plant():
    train = P.training_plants(8, seed=0)
    assert train[0] == StageParams()
    test = P.test_plants()
    assert len(test) == 20 and len({p.to_dict().__repr__() for p in test}) == 20
    test_omegas = {tuple(p.omega) for p in test}
    for p in train[1:]:
        assert p != StageParams()
        assert tuple(p.omega) not in test_omegas
    # the documented definition of a test plant
    assert test[0] == StageParams().randomize(1000)
    # the real risk is a shared stream, not a chance coincidence: a training seed equal to
    # a test plant's seed must still give other plants (the streams are salted apart)
    for s in P.TEST_PLANT_SEEDS:
        drawn = P.training_plants(3, seed=s)[1:]
        assert all(tuple(p.omega) not in test_omegas for p in drawn)
    with pytest.raises(ValueError, match="n=0 must be an integer >= 1"):
        P.training_plants(0)


def test_speed_variant_divides_the_duration_keeps_the_amplitude():
    name = next(iter(default_calibration()["references"]))
    r1 = calibrated_reference(name)
    r5 = calibrated_reference(name, speed=5.0)
    assert r5.info["duration"] == pytest.approx(r1.info["duration"] / 5.0, rel=1e-3)
    np.testing.assert_allclose(r5.info["amplitude"], r1.info["amplitude"])
    assert r5.info["speed"] == 5.0
    with pytest.raises(ValueError, match=r"speed=0.5 must be in \[1, 100\]"):
        calibrated_reference(name, speed=0.5)


def test_band_references_take_the_bands_in_turn():
    """Curve i is drawn in band i mod 6, with the band's frequencies and peak amplitude."""
    from ztt_env.protocol import SPEED_BANDS, band_references

    assert [b.name for b in SPEED_BANDS] == ["very_slow", "slow", "medium", "fast", "fast20",
                                             "fast50"]
    refs = band_references("train", range(11, 11 + len(SPEED_BANDS) + 1), duration=1.0)
    for i, r in enumerate(refs):
        band = SPEED_BANDS[i % len(SPEED_BANDS)]
        opt = r.info["options"]
        assert (opt["min_freq"], opt["max_freq"]) == (band.min_freq, band.max_freq)
        assert opt["spacing"] == band.spacing
        f = np.asarray(r.info["frequencies_hz"])
        assert np.all((f >= band.min_freq) & (f <= band.max_freq))
        peak = np.max(np.abs(r.pos[r.metric_start:]), axis=0)
        assert np.all(peak <= band.peak() * (1 + 1e-9))
    assert P.SPEED_BANDS[-1].peak()[0] < P.SPEED_BANDS[-1].peak()[1]  # per-axis peaks
    with pytest.raises(ValueError, match="amplitude"):
        P.Band(1.0, 2.0, (0.1, 0.2), 0.5)
    with pytest.raises(ValueError, match="min_freq <= max_freq"):
        P.Band(2.0, 1.0, 0.1, 0.5)


def test_log_spacing_draws_log_uniform_frequencies_and_keeps_the_other_draws():
    from ztt_env.references import make_reference

    lin = make_reference("random", seed=3, duration=1.0, min_freq=10.0, max_freq=1000.0)
    log = make_reference("random", seed=3, duration=1.0, min_freq=10.0, max_freq=1000.0,
                         spacing="log")
    fl, fg = np.asarray(lin.info["frequencies_hz"]), np.asarray(log.info["frequencies_hz"])
    # the same uniform draws u, mapped to lo + (hi - lo) u and to lo (hi / lo) ** u
    np.testing.assert_allclose(np.log(fg / 10.0) / np.log(100.0), (fl - 10.0) / 990.0)
    assert lin.info["scale"] == log.info["scale"]
    with pytest.raises(ValueError, match="spacing"):
        make_reference("random", seed=3, spacing="octaves")


def test_the_moves_band_gives_rest_to_rest_curves():
    """With :data:`BANDS_WITH_MOVES` the last curve of each round is a moves curve in its range."""
    import numpy as np

    from ztt_env.protocol import BANDS_WITH_MOVES, MOVES_BAND, SPEED_BANDS, band_references
    from ztt_env.references import DEFAULT_AMPLITUDE

    assert BANDS_WITH_MOVES == SPEED_BANDS + (MOVES_BAND,)
    assert "kind" not in SPEED_BANDS[0].options()  # the tuner's curves are unchanged
    n = len(BANDS_WITH_MOVES)
    refs = band_references("validation", range(10_000, 10_000 + n), duration=1.0,
                           bands=BANDS_WITH_MOVES)
    assert [r.info.get("kind") for r in refs] == [None] * (n - 1) + ["moves"]
    refs = refs[n - 5:]  # the moves curve is the 5th of these
    opt = refs[4].info["options"]
    assert (opt["kind"], opt["min_freq"], opt["max_freq"]) == ("moves", 2.0, 300.0)
    peak = np.max(np.abs(refs[4].pos), axis=0)
    assert np.all(peak <= MOVES_BAND.amplitude * np.asarray(DEFAULT_AMPLITUDE) * (1 + 1e-9))


# ------------------------------------------------ the bands cover the test shapes' content
def test_velocity_frequencies_and_peaks_of_known_signals():
    from ztt_env.references import make_reference, reference_content, velocity_frequency

    dt, t = 1e-4, np.arange(20_000) * 1e-4  # 2 s
    v = np.column_stack([np.sin(2 * np.pi * 5.0 * t),  # one line at 5 Hz
                         np.sin(2 * np.pi * 5.0 * t) + 3.0 * np.sin(2 * np.pi * 50.0 * t),
                         np.full_like(t, 2.0)])  # constant speed: a ramp
    np.testing.assert_allclose(velocity_frequency(v, dt, 0.5), [5.0, 50.0, 0.0])
    np.testing.assert_allclose(velocity_frequency(v, dt, 0.05), [5.0, 5.0, 0.0])
    r = make_reference("random", seed=1, duration=1.0)
    c = reference_content(r)
    np.testing.assert_array_equal(c.peak_velocity, np.abs(r.vel[r.metric_start:]).max(0))
    np.testing.assert_array_equal(c.peak_acceleration, np.abs(r.acc[r.metric_start:]).max(0))


@pytest.fixture(scope="module")
def band_spreads():
    return [P.band_content(b, 60, seed=99) for b in P.SPEED_BANDS + (P.MOVES_BAND,)]


def test_every_test_shape_at_every_speed_is_covered_by_a_speed_band(band_spreads):
    """From the shapes' definitions only: per test shape, speed and axis, the median
    frequency of the velocity's energy lies in a speed band's frequency range and that
    band's curves reach the axis's peak velocity and acceleration; every band covers
    something."""
    speed_spreads = band_spreads[:len(P.SPEED_BANDS)]
    used: set[str] = set()
    for name in P.TEST_REFERENCES:
        for k in P.TEST_SPEEDS:
            c = reference_content(calibrated_reference(name, speed=k))
            cover = P.band_coverage(speed_spreads, c)
            for ax in range(3):
                assert cover[ax], f"{name} x{k:g} axis {ax}: no band covers it"
                used.update(cover[ax])
    assert used == {b.name for b in P.SPEED_BANDS}
    # the bands added for x20 and x50 are the ones that cover the logo's strokes there
    logo50 = reference_content(calibrated_reference("logo", speed=50.0))
    assert P.band_coverage(speed_spreads, logo50)[2] == ["fast50"]


def test_the_moves_band_reaches_the_fastest_move_of_the_test_shapes():
    """The logo's shortest rest-to-rest move at x50 lasts longer than the band's shortest."""
    r = calibrated_reference("logo", speed=50.0)
    v = r.vel[r.metric_start:]
    rest = np.all(v == 0.0, axis=1)
    edges = np.flatnonzero(np.diff(rest.astype(int)))
    moves = np.diff(edges)[::2] * r.dt  # [rest->move, move->rest] pairs
    assert moves.min() >= 1.0 / P.MOVES_BAND.max_freq


def test_the_test_shapes_at_x50_need_a_fraction_of_the_amplifier_range():
    """The inverse nominal model's voltage on every test shape at x50 stays inside 0-100 V
    with a wide margin, and the shapes keep every probe inside its range."""
    from ztt_env import nominal_model
    from ztt_env.plant.packing import allocation_matrix
    from ztt_env.references import probe_margin

    nm, p = nominal_model(), StageParams()
    for name in P.TEST_REFERENCES:
        r = calibrated_reference(name, speed=50.0)
        v = p.v_bias + (nm.m * r.acc + nm.c * r.vel + nm.k * r.pos) @ allocation_matrix(p).T
        assert 30.0 < v.min() and v.max() < 70.0, (name, v.min(), v.max())
        assert probe_margin(r) > 5e-6


def test_the_papers_smc_ndo_runs_every_band_without_divergence_or_saturation():
    """The score's denominator must exist on every training and validation curve: the
    paper's SMC-NDO never diverges, saturates or leaves a probe's range on the bands'
    curves (the bound that fixes the top of the fast50 band, docs/tuning.md)."""
    from baselines import make_controller
    from baselines.evaluate import evaluate

    plants = P.training_plants(4, seed=5)
    for split, first in (("train", 0), ("validation", 10_000)):
        refs = P.band_references(split, range(first + 40, first + 40 + 2 * len(P.SPEED_BANDS)),
                                 duration=1.0, lead_in=0.3, dwell=0.1)
        noise = np.arange(len(refs) * len(plants)).reshape(len(refs), len(plants))
        ev = evaluate([make_controller("smc_ndo")], refs, plants, noise)
        assert not ev.diverged.any() and ev.feasible.all()
