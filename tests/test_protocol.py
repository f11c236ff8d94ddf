"""The docs/model.md §7 evaluation protocol: splits that cannot leak into each other."""

import numpy as np
import pytest

from ztt_env import StageParams
from ztt_env import protocol as P
from ztt_env.calibration import calibrated_reference, default_calibration


def test_splits_are_disjoint_and_as_documented():
    assert set(P.TRAIN_REFERENCE_SEEDS).isdisjoint(P.VALIDATION_REFERENCE_SEEDS)
    assert min(P.TRAIN_REFERENCE_SEEDS) == 0 and max(P.TRAIN_REFERENCE_SEEDS) == 9_999
    assert min(P.VALIDATION_REFERENCE_SEEDS) == 10_000
    assert max(P.VALIDATION_REFERENCE_SEEDS) == 19_999
    assert len(P.TEST_PLANT_SEEDS) == 20 and len(P.TEST_NOISE_SEEDS) == 5
    assert set(P.TEST_REFERENCES) == {"star", "logo", "spiral"}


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
    """Curve i is drawn in band i mod 4, with the band's frequencies and peak amplitude."""
    import numpy as np

    from ztt_env.protocol import SPEED_BANDS, band_references
    from ztt_env.references import DEFAULT_AMPLITUDE

    refs = band_references("train", [11, 12, 13, 14, 15], duration=1.0)
    for i, r in enumerate(refs):
        band = SPEED_BANDS[i % len(SPEED_BANDS)]
        opt = r.info["options"]
        assert (opt["min_freq"], opt["max_freq"]) == (band.min_freq, band.max_freq)
        peak = np.max(np.abs(r.pos[r.metric_start:]), axis=0)
        assert np.all(peak <= band.amplitude * np.asarray(DEFAULT_AMPLITUDE) * (1 + 1e-9))
    assert [b.name for b in SPEED_BANDS] == ["very_slow", "slow", "medium", "fast"]


def test_the_moves_band_gives_rest_to_rest_curves():
    """With :data:`BANDS_WITH_MOVES` curve 4 of each 5 is a moves curve in the band's range."""
    import numpy as np

    from ztt_env.protocol import BANDS_WITH_MOVES, MOVES_BAND, SPEED_BANDS, band_references
    from ztt_env.references import DEFAULT_AMPLITUDE

    assert BANDS_WITH_MOVES == SPEED_BANDS + (MOVES_BAND,)
    assert "kind" not in SPEED_BANDS[0].options()  # the tuner's curves are unchanged
    refs = band_references("validation", range(10_000, 10_005), duration=1.0,
                           bands=BANDS_WITH_MOVES)
    assert [r.info.get("kind") for r in refs] == [None] * 4 + ["moves"]
    opt = refs[4].info["options"]
    assert (opt["kind"], opt["min_freq"], opt["max_freq"]) == ("moves", 2.0, 200.0)
    peak = np.max(np.abs(refs[4].pos), axis=0)
    assert np.all(peak <= MOVES_BAND.amplitude * np.asarray(DEFAULT_AMPLITUDE) * (1 + 1e-9))
