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

The training and validation curves are drawn in the speed bands
:data:`SPEED_BANDS` (and, for residual agents, :data:`MOVES_BAND`), which
cover the test shapes' content at every test speed, computed from their
definitions: :func:`band_content`, :func:`band_covers` and
:func:`band_coverage` (``benchmarks/band_coverage.py`` prints the table).

This module knows references and plants only (no controller): the scoring of
a controller on a set lives with the controllers and the tuner.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ztt_env.params import DEFAULT_DT, RandomizationSpec, StageParams
from ztt_env.references import (
    DEFAULT_AMPLITUDE,
    Content,
    Reference,
    make_reference,
    reference_content,
)
from ztt_env.validation import check_int

__all__ = [
    "SPLITS",
    "TRAIN_REFERENCE_SEEDS",
    "VALIDATION_REFERENCE_SEEDS",
    "TEST_REFERENCES",
    "TEST_SPEEDS",
    "TEST_NOISE_SEEDS",
    "TEST_PLANT_SEEDS",
    "TEST_PLANT_NOISE_SEED",
    "VALIDATION_NOISE_SEED",
    "CALIBRATION_NOISE_SEEDS",
    "ILC_TRIAL_SEED_BASE",
    "ILC_IDENTIFICATION_SEED_BASE",
    "ILC_TRAINING_SEED_BASE",
    "TWIN_EXPERIMENT_SEED",
    "ilc_training_seeds",
    "MAX_SEED",
    "check_reference_seed",
    "reference_seeds",
    "random_references",
    "Band",
    "SPEED_BANDS",
    "MOVES_BAND",
    "BANDS_WITH_MOVES",
    "CONTENT_CURVE",
    "BandContent",
    "band_content",
    "band_covers",
    "band_coverage",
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
TEST_SPEEDS: tuple[float, ...] = (1.0, 5.0, 20.0, 50.0)
#: Sensor-noise seeds of the nominal-plant test runs.
TEST_NOISE_SEEDS: range = range(0, 5)
#: Seeds of the randomised test plants (``StageParams().randomize(seed)``).
TEST_PLANT_SEEDS: range = range(1000, 1020)
#: Sensor-noise seed of every test run on a randomised test plant.
TEST_PLANT_NOISE_SEED = 0
#: Sensor-noise seed of the agents' validation runs (``agents.validation``).
VALIDATION_NOISE_SEED = 0
#: Sensor-noise seeds of the calibration runs (``ztt calibrate``); the benchmark refuses
#: them, so no reported cell is measured on the noise it was fitted on.
CALIBRATION_NOISE_SEEDS: tuple[int, ...] = (900_001, 900_002, 900_003)
#: Noise seeds of ILC's learning trials on one plant by default
#: (``baselines.ilc.learn_ilc``): trial ``j`` has ``ILC_TRIAL_SEED_BASE + j``.
ILC_TRIAL_SEED_BASE = 70_000
#: Noise seeds of ILC's identification runs by default start here.
ILC_IDENTIFICATION_SEED_BASE = 80_000
#: First training noise seed of ILC on many runs (the scoreboard's ILC row,
#: :func:`ilc_training_seeds`); no evaluation or calibration seed is as large.
ILC_TRAINING_SEED_BASE = 7_000_000
#: Sensor-noise seed of the identification experiment a twin entry plays on each plant
#: (``ztt.scoreboard.twin_entry``): not a test, calibration or ILC seed.
TWIN_EXPERIMENT_SEED = 8_000_000
#: Largest seed a study or a training run takes: Optuna's samplers and SB3 (numpy's
#: legacy generator) take an unsigned 32-bit seed.
MAX_SEED: int = 2**32 - 1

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
                      duration: float = 2.0, dt: float = DEFAULT_DT,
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
    amplitude : float or tuple of 3 float
        Peak per axis as a fraction of the default amplitude (Z 12 µm,
        θx 370 µrad, θy 220 µrad): one fraction for the three axes, or one
        per axis (Z, θx, θy).
    min_scale : float
        Lowest peak drawn per curve, as a fraction of ``amplitude``.
    name : str
        A label (e.g. for validation groups).
    kind : {"sines", "moves"}
        The ``random`` shape's ``kind``: sums of sinusoids or rest-to-rest moves.
    spacing : {"linear", "log"}
        How the sinusoids' frequencies are drawn in ``[min_freq, max_freq]``:
        uniform or log-uniform (``kind="sines"`` only; moves are always
        log-uniform).
    """

    min_freq: float
    max_freq: float
    amplitude: float | tuple[float, float, float]
    min_scale: float
    name: str = ""
    kind: str = "sines"
    spacing: str = "linear"

    def __post_init__(self) -> None:
        a = np.asarray(self.amplitude, dtype=float)
        if a.shape not in ((), (3,)) or not np.all(np.isfinite(a)) or not np.all(a > 0):
            raise ValueError(f"amplitude={self.amplitude!r} must be a fraction > 0 or three "
                             "of them (Z, theta_x, theta_y)")
        if not 0.0 < self.min_freq <= self.max_freq:
            raise ValueError(f"frequencies [{self.min_freq!r}, {self.max_freq!r}] Hz must "
                             "satisfy 0 < min_freq <= max_freq")

    def peak(self) -> np.ndarray:
        """Largest peak of a curve of this band per axis, shape (3,) [m, rad, rad]."""
        return DEFAULT_AMPLITUDE * np.asarray(self.amplitude, dtype=float)

    def options(self) -> dict[str, Any]:
        """Options of :func:`random_references` for this band."""
        opts: dict[str, Any] = {"min_freq": self.min_freq, "max_freq": self.max_freq,
                                "min_scale": self.min_scale, "amplitude": self.peak()}
        if self.kind != "sines":
            opts["kind"] = self.kind
        if self.spacing != "linear":
            opts["spacing"] = self.spacing
        return opts


#: Speed bands of the training and validation curves of tuned and learned
#: controllers, a curve in each in turn. They span the test shapes'
#: *definitions* at ×1, ×5, ×20 and ×50 (never their results): for every
#: test shape, speed and axis, the median frequency of the reference
#: velocity's energy lies in a band's frequency range, and that band's curves
#: reach the axis's peak velocity and acceleration (:func:`band_covers`;
#: ``python benchmarks/band_coverage.py`` prints the table, docs/model.md §7
#: and docs/tuning.md give the reasoning). Very slow (0.02–0.2 Hz at 30 %
#: amplitude: star and spiral at ×1), slow (0.1–1 Hz: star and spiral at ×5),
#: medium (0.5–4 Hz: star and spiral at ×20 and ×50), fast at a quarter of the
#: amplitude (3–15 Hz: the logo's θy strokes at ×5), fast20 at a quarter
#: (5–70 Hz: the logo's θ strokes at ×20) and fast50, log-spaced, at a tenth
#: (θ) and a twentieth (Z) (15–400 Hz: the logo's θy strokes at ×50 and its Z
#: pen lifts at ×20 and ×50). Above 400 Hz, or with more Z, the paper's
#: SMC-NDO (the score's denominator) diverges on some curves.
SPEED_BANDS: tuple[Band, ...] = (
    Band(0.02, 0.2, 0.3, 0.1, "very_slow"),
    Band(0.1, 1.0, 1.0, 0.05, "slow"),
    Band(0.5, 4.0, 1.0, 0.02, "medium"),
    Band(3.0, 15.0, 0.25, 0.05, "fast"),
    Band(5.0, 70.0, 0.25, 0.05, "fast20"),
    Band(15.0, 400.0, (0.05, 0.1, 0.1), 0.05, "fast50", spacing="log"),
)

#: Rest-to-rest moves of every duration from 3.3 ms (the logo's pen-up moves
#: at ×50 last 3.6 ms, the fastest move of the test shapes) to 0.5 s, to
#: random levels of every size up to 30 % of the amplitude, each followed by
#: a rest. Sums of sinusoids never rest; a feed-forward fitted on them alone
#: can be wrong on fast moves from rest (docs/agents.md measures it).
MOVES_BAND: Band = Band(2.0, 300.0, 0.3, 0.02, "moves", kind="moves")

#: The speed bands and the moves band: the curves of residual agents.
BANDS_WITH_MOVES: tuple[Band, ...] = SPEED_BANDS + (MOVES_BAND,)

#: Layout of the curves :func:`band_content` draws by default: the tuner's
#: (1 s path proper after a 0.3 s lead-in and a 0.1 s dwell) [s].
CONTENT_CURVE: dict[str, float] = {"duration": 1.0, "lead_in": 0.3, "dwell": 0.1}


@dataclass(frozen=True)
class BandContent:
    """The spread of the motion content of a band's curves, per axis.

    Attributes
    ----------
    band : Band
    n_curves : int
        Curves drawn (training seeds).
    peak_velocity, peak_acceleration : numpy.ndarray, shape (2, 3)
        5th and 95th percentile over the curves of the per-axis peak
        |velocity| [m/s, rad/s] and |acceleration| [m/s², rad/s²].
    f50 : numpy.ndarray, shape (2, 3)
        5th and 95th percentile of the median frequency of the velocity's
        energy [Hz].
    """

    band: Band
    n_curves: int
    peak_velocity: np.ndarray
    peak_acceleration: np.ndarray
    f50: np.ndarray


def band_content(band: Band, n_curves: int = 200, seed: int = 0, *,
                 duration: float = CONTENT_CURVE["duration"],
                 lead_in: float = CONTENT_CURVE["lead_in"],
                 dwell: float = CONTENT_CURVE["dwell"], dt: float = DEFAULT_DT) -> BandContent:
    """Draw ``n_curves`` training curves of ``band`` and measure the spread of their content.

    Parameters
    ----------
    band : Band
    n_curves : int
        Curves, >= 2 (seeds from :func:`reference_seeds` ("train", n, seed)).
    seed : int
        Seed of the seed draw.
    duration, lead_in, dwell : float
        Layout of each curve [s] (default the tuner's, :data:`CONTENT_CURVE`).
    dt : float
        Sample period [s].

    Returns
    -------
    BandContent
    """
    n_curves = check_int("n_curves", n_curves, 2)
    refs = band_references("train", reference_seeds("train", n_curves, seed),
                           duration=duration, bands=[band], lead_in=lead_in, dwell=dwell,
                           dt=dt)
    cs = [reference_content(r) for r in refs]

    def spread(name: str) -> np.ndarray:
        return np.percentile(np.array([getattr(c, name) for c in cs]), [5.0, 95.0], axis=0)

    return BandContent(band, n_curves, spread("peak_velocity"), spread("peak_acceleration"),
                       spread("f50"))


def band_covers(bc: BandContent, content: Content) -> np.ndarray:
    """Per axis, whether a band covers a reference's content.

    A band covers an axis if the median frequency of the axis's velocity
    energy lies in the band's frequency range ``[min_freq, max_freq]`` (an
    axis with a median of 0, a constant-speed ramp or no motion, is in every
    range) and the band's curves reach the axis's peak velocity and peak
    acceleration (their 95th percentiles are at least the axis's).

    Parameters
    ----------
    bc : BandContent
        The band's spread (:func:`band_content`).
    content : Content
        The reference's content (:func:`ztt_env.references.reference_content`).

    Returns
    -------
    numpy.ndarray of bool, shape (3,)
    """
    b = bc.band
    f = content.f50
    in_range = (f == 0.0) | ((f >= b.min_freq) & (f <= b.max_freq))
    return (in_range & (content.peak_velocity <= bc.peak_velocity[1])
            & (content.peak_acceleration <= bc.peak_acceleration[1]))


def band_coverage(contents: Sequence[BandContent], content: Content) -> list[list[str]]:
    """Names of the bands that cover each axis of a reference's content.

    Parameters
    ----------
    contents : sequence of BandContent
        One per band (:func:`band_content`).
    content : Content

    Returns
    -------
    list of 3 lists of str
        Per axis (Z, θx, θy), the names of the covering bands, in the order given.
    """
    cover = [band_covers(bc, content) for bc in contents]
    return [[bc.band.name for bc, c in zip(contents, cover, strict=True) if c[ax]]
            for ax in range(3)]


def band_references(split: str, seeds: Sequence[int] | np.ndarray, *,
                    duration: float = 2.0, bands: Sequence[Band] = SPEED_BANDS,
                    dt: float = DEFAULT_DT, **options: Any) -> list[Reference]:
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


def ilc_training_seeds(n_runs: int, trials: int) -> np.ndarray:
    """Training noise seeds of ILC learning on many runs: run ``i``, trial ``j`` (0: the base).

    Parameters
    ----------
    n_runs, trials : int
        Runs, and learning trials after the base trial.

    Returns
    -------
    numpy.ndarray of int64, shape (n_runs, trials + 1)
        ``ILC_TRAINING_SEED_BASE + i * (trials + 1) + j``: distinct, and none is
        an evaluation seed (:data:`TEST_NOISE_SEEDS`, :data:`TEST_PLANT_NOISE_SEED`)
        or a calibration seed.
    """
    per = int(trials) + 1
    return (ILC_TRAINING_SEED_BASE
            + np.arange(n_runs, dtype=np.int64)[:, None] * per
            + np.arange(per, dtype=np.int64)[None, :])
