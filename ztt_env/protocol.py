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
from typing import Any

import numpy as np

from ztt_env.params import RandomizationSpec, StageParams
from ztt_env.references import Reference, make_reference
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
