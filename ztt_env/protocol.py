"""The evaluation protocol for tuned and learned controllers (docs/model.md §7).

One protocol, so that tuned gains, residual agents and the baselines are
compared on the same work and none of them is chosen on what it is judged on:

- **train** (tuning objectives, RL rollouts): ``random`` references with seeds
  in :data:`TRAIN_REFERENCE_SEEDS`, on the nominal plant and on
  domain-randomised plants drawn by :func:`training_plants`;
- **validate** (best trial, early stopping, checkpoints): ``random``
  references with seeds in :data:`VALIDATION_REFERENCE_SEEDS`;
- **test** (reported only): :data:`TEST_REFERENCES` as calibrated, at the
  speeds :data:`TEST_SPEEDS`, on the nominal plant (noise seeds
  :data:`TEST_NOISE_SEEDS`) and on the randomised plants of
  :func:`test_plants` (plant seeds :data:`TEST_PLANT_SEEDS`).

This module knows references and plants only (no controller): the scoring of
a controller on a set lives with the controllers and the tuner.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ztt_env.params import RandomizationSpec, StageParams
from ztt_env.references import DEFAULT_AMPLITUDE, Reference, make_reference
from ztt_env.validation import check_int

__all__ = [
    "SPLITS",
    "TRAIN_REFERENCE_SEEDS",
    "VALIDATION_REFERENCE_SEEDS",
    "TEST_REFERENCES",
    "TEST_SPEEDS",
    "TEST_NOISE_SEEDS",
    "TEST_PLANT_SEEDS",
    "check_reference_seed",
    "reference_seeds",
    "random_references",
    "Band",
    "SPEED_BANDS",
    "MOVES_BAND",
    "BANDS_WITH_MOVES",
    "band_references",
    "training_plants",
    "test_plants",
]

#: Seeds of the ``random`` references a controller may train on.
TRAIN_REFERENCE_SEEDS: range = range(0, 10_000)
#: Seeds of the ``random`` references that choose (best trial, checkpoint).
VALIDATION_REFERENCE_SEEDS: range = range(10_000, 20_000)
#: Seed ranges by split name.
SPLITS: dict[str, range] = {"train": TRAIN_REFERENCE_SEEDS,
                            "validation": VALIDATION_REFERENCE_SEEDS}
#: The paper's references, reported only (never trained or chosen on).
TEST_REFERENCES: tuple[str, ...] = ("star", "logo", "spiral")
#: Speed factors of the test references: ×k divides the calibrated duration by k.
TEST_SPEEDS: tuple[float, ...] = (1.0, 5.0)
#: Sensor-noise seeds of the nominal-plant test runs.
TEST_NOISE_SEEDS: range = range(0, 5)
#: Seeds of the randomised test plants (``StageParams().randomize(seed)``).
TEST_PLANT_SEEDS: range = range(1000, 1020)

# salt of the training-plant streams, so that no training plant is a test plant
_TRAIN_PLANT_SALT = 0x7A7474


def _split_range(split: str) -> range:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; allowed: {sorted(SPLITS)} (the test "
                         f"split is {list(TEST_REFERENCES)}, not random curves)")
    return SPLITS[split]


def check_reference_seed(split: str, seed: int) -> int:
    """Return ``seed`` if it belongs to ``split``'s range; raise otherwise.

    Raises
    ------
    ValueError
        On an unknown split or a seed outside its range (the message gives
        the range).
    """
    r = _split_range(split)
    try:
        return check_int("seed", seed, r.start, r.stop - 1)
    except ValueError:
        raise ValueError(f"seed={seed!r} is not a {split} reference seed; allowed "
                         f"[{r.start}, {r.stop})") from None


def reference_seeds(split: str, n: int, seed: int = 0) -> np.ndarray:
    """Draw ``n`` distinct reference seeds of ``split``, reproducibly from ``seed``.

    Parameters
    ----------
    split : {"train", "validation"}
    n : int
        How many, in [1, size of the split's range].
    seed : int
        Seed of the draw.

    Returns
    -------
    numpy.ndarray of int64, shape (n,)
    """
    r = _split_range(split)
    n = check_int("n", n, 1, len(r))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), r.start]))
    return (r.start + rng.choice(len(r), size=int(n), replace=False)).astype(np.int64)


def random_references(split: str, seeds: Sequence[int] | np.ndarray, *,
                      duration: float = 2.0, dt: float = 1e-4,
                      **options: Any) -> list[Reference]:
    """Build the ``random`` references of ``split`` with the given seeds.

    Parameters
    ----------
    split : {"train", "validation"}
    seeds : array_like of int, shape (n,)
        Reference seeds, each inside the split's range.
    duration : float
        Path proper of each curve [s] (lead-in 0.5 s and dwell 0.2 s on top).
    dt : float
        Sample period [s].
    **options
        Options of the ``random`` shape (``max_freq``, ``min_scale``, ...;
        see :func:`ztt_env.references.make_reference`).

    Returns
    -------
    list of Reference
        All of the same length.
    """
    return [make_reference("random", seed=check_reference_seed(split, int(s)),
                           duration=duration, dt=dt, **options)
            for s in np.asarray(seeds).ravel()]


@dataclass(frozen=True)
class Band:
    """One speed band of the ``random`` curves.

    Parameters
    ----------
    min_freq, max_freq : float
        Range of the sinusoids' frequencies [Hz]; with ``kind="moves"``, of
        the inverse move durations.
    amplitude : float
        Peak per axis as a fraction of the default amplitude (Z 12 µm,
        θx 370 µrad, θy 220 µrad).
    min_scale : float
        Lowest peak drawn per curve, as a fraction of ``amplitude``.
    name : str
        A label (e.g. for validation groups).
    kind : {"sines", "moves"}
        The ``random`` shape's ``kind``: sums of sinusoids or rest-to-rest moves.
    """

    min_freq: float
    max_freq: float
    amplitude: float
    min_scale: float
    name: str = ""
    kind: str = "sines"

    def options(self) -> dict[str, Any]:
        """Options of :func:`random_references` for this band."""
        opts = {"min_freq": self.min_freq, "max_freq": self.max_freq,
                "min_scale": self.min_scale,
                "amplitude": DEFAULT_AMPLITUDE * self.amplitude}
        if self.kind != "sines":
            opts["kind"] = self.kind
        return opts


#: Speed bands of the training and validation curves of tuned and learned
#: controllers, a curve in each in turn. They span the test shapes'
#: *definitions* (never their results; docs/tuning.md gives the reasoning):
#: per-axis RMS speeds at ×1 and ×5 from 0.9 µm/s and 6 µrad/s up to 6 µm/s
#: and 880 µrad/s, with content up to ~30 Hz in the logo's strokes: very slow
#: (0.02–0.2 Hz at 30 % amplitude: star and spiral at ×1), slow (0.1–1 Hz: star
#: and spiral at ×5), medium (0.5–4 Hz: the logo at ×1) and fast at a quarter
#: of the amplitude (3–15 Hz: the logo's rest-to-rest strokes at ×5).
SPEED_BANDS: tuple[Band, ...] = (
    Band(0.02, 0.2, 0.3, 0.1, "very_slow"),
    Band(0.1, 1.0, 1.0, 0.05, "slow"),
    Band(0.5, 4.0, 1.0, 0.02, "medium"),
    Band(3.0, 15.0, 0.25, 0.05, "fast"),
)

#: Rest-to-rest moves of every duration from 5 ms (the staircase's default
#: transition, the fastest move of the package's shapes) to 0.5 s, to random
#: levels of every size up to 30 % of the amplitude, each followed by a rest.
#: Sums of sinusoids never rest; a feed-forward fitted on them alone can be
#: wrong on fast moves from rest (docs/agents.md measures it).
MOVES_BAND: Band = Band(2.0, 200.0, 0.3, 0.02, "moves", kind="moves")

#: The speed bands and the moves band: the curves of residual agents.
BANDS_WITH_MOVES: tuple[Band, ...] = SPEED_BANDS + (MOVES_BAND,)


def band_references(split: str, seeds: Sequence[int] | np.ndarray, *,
                    duration: float = 2.0, bands: Sequence[Band] = SPEED_BANDS,
                    dt: float = 1e-4, **options: Any) -> list[Reference]:
    """Build ``random`` references of ``split``, curve ``i`` in band ``i mod len(bands)``.

    The arguments are those of :func:`random_references` (``seeds`` of shape
    (n,), ``duration`` of the path proper [s], ``dt`` [s], further ``random``
    options such as ``n_components`` or ``lead_in``), plus ``bands``, a
    sequence of :class:`Band` whose options override those given.

    Returns
    -------
    list of Reference
    """
    if not bands:
        raise ValueError("bands must not be empty")
    return [random_references(split, [int(s)], duration=duration, dt=dt,
                              **{**options, **bands[i % len(bands)].options()})[0]
            for i, s in enumerate(np.asarray(seeds).ravel())]


def training_plants(n: int, seed: int = 0, nominal: StageParams | None = None,
                    spec: RandomizationSpec | None = None) -> list[StageParams]:
    """Return ``n`` training plants: the nominal one, then ``n - 1`` randomised ones.

    The randomised plants come from streams salted apart from the plain
    integer seeds of :func:`test_plants`, so no training plant is a test plant.

    Parameters
    ----------
    n : int
        Number of plants, >= 1.
    seed : int
        Seed of the draws.
    nominal : StageParams, optional
        The nominal plant (default ``StageParams()``).
    spec : RandomizationSpec, optional
        Randomisation ranges (default ``RandomizationSpec()``).

    Returns
    -------
    list of StageParams, length n
    """
    n = check_int("n", n, 1)
    base = StageParams() if nominal is None else nominal
    ss = np.random.SeedSequence([_TRAIN_PLANT_SALT, int(seed)])
    return [base] + [base.randomize(np.random.default_rng(child), spec)
                     for child in ss.spawn(int(n) - 1)]


def test_plants(nominal: StageParams | None = None,
                spec: RandomizationSpec | None = None,
                seeds: Sequence[int] = TEST_PLANT_SEEDS) -> list[StageParams]:
    """Return the randomised test plants: ``nominal.randomize(s, spec)`` for each seed.

    Parameters
    ----------
    nominal : StageParams, optional
        Default ``StageParams()``.
    spec : RandomizationSpec, optional
        Default ``RandomizationSpec()``.
    seeds : sequence of int
        Default :data:`TEST_PLANT_SEEDS` (20 plants).

    Returns
    -------
    list of StageParams
    """
    base = StageParams() if nominal is None else nominal
    return [base.randomize(int(s), spec) for s in seeds]


test_plants.__test__ = False  # type: ignore[attr-defined]  # not a pytest test
