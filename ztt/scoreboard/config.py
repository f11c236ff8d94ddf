"""What a scoreboard run does (:class:`ScoreboardConfig`) and its runs: references and plants.

Each reference at each speed is a :class:`Case`; each case runs on every
run of the :class:`Layout`: the nominal plant with its noise seeds and the
randomised test plants, each also noise-free.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ztt.scoreboard.entries import Entry, unique_name
from ztt_env import StageParams
from ztt_env.calibration import calibrated_reference, load_calibration
from ztt_env.protocol import (
    TEST_NOISE_SEEDS,
    TEST_PLANT_NOISE_SEED,
    TEST_PLANT_SEEDS,
    TEST_REFERENCES,
    TEST_SPEEDS,
    test_plants,
)
from ztt_env.references import Reference, load_reference

#: Plant sets of a cell.
PLANT_SETS: tuple[str, ...] = ("nominal", "test")
#: ``--quick`` traces each calibrated reference at ×1 over this fraction of its duration
#: and amplitudes (the same speed; lead-in and dwell keep their length); at ×k over
#: ``min(1, k * QUICK_TIME_SCALE)`` (:func:`quick_time_scale`), so that every speed's path
#: lasts as long as the ×1 one (the logo's strokes need a few ms each).
QUICK_TIME_SCALE = 0.015
#: ``--quick`` runs the nominal plant with noise seed 0 only and this many test plants.
QUICK_TEST_PLANTS = 2


@dataclass(frozen=True)
class ScoreboardConfig:
    """What a scoreboard run does.

    Parameters
    ----------
    entries : sequence of Entry
    references : sequence of str or Reference
        Calibrated test names (run at every speed), CSV paths and
        :class:`~ztt_env.references.Reference` objects (run as given, reported
        at ×1). Default :data:`~ztt_env.protocol.TEST_REFERENCES`.
    speeds : sequence of float
        Speed factors in [1, 100] (default :data:`~ztt_env.protocol.TEST_SPEEDS`).
    nominal_only : bool
        Skip the test plants.
    quick : bool
        References at :data:`QUICK_TIME_SCALE`, the nominal plant with noise
        seed 0 and :data:`QUICK_TEST_PLANTS` test plants: a smoke run whose
        numbers are not comparable.
    noise_seeds : sequence of int, optional
        Nominal-plant noise seeds (default :data:`~ztt_env.protocol.TEST_NOISE_SEEDS`).
    plants : sequence of StageParams, optional
        Test plants (default :func:`~ztt_env.protocol.test_plants` around ``nominal``),
        noise seed 0 each.
    nominal : StageParams, optional
        The nominal plant set's plant (default the paper's stage; ``--plant``, e.g. a
        ``ztt identify`` twin); the default test plants are drawn around it.
    calibration : str or Path, optional
        Calibration file (default the packaged one).
    notes : sequence of str
        Lines recorded in the output (e.g. skipped entries).
    ilc_process : bool
        Run the ILC and twin entries in processes of their own (up to
        ``estimates.LEARNED_WORKERS``), beside the other entries, when the
        machine has two cores or more (default True).
    """

    entries: Sequence[Entry]
    references: Sequence[str | Reference] = TEST_REFERENCES
    speeds: Sequence[float] = TEST_SPEEDS
    nominal_only: bool = False
    quick: bool = False
    noise_seeds: Sequence[int] | None = None
    plants: Sequence[StageParams] | None = None
    nominal: StageParams | None = None
    calibration: str | Path | None = None
    notes: Sequence[str] = ()
    ilc_process: bool = True

    def __post_init__(self) -> None:
        names = [e.name for e in self.entries]
        if not names:
            raise ValueError("no entries to run")
        if len(set(names)) != len(names):
            raise ValueError(f"entry names repeat: {names}")
        if not self.references:
            raise ValueError("--references: no references")
        if not self.speeds:
            raise ValueError("--speeds: no speeds")
        for k in self.speeds:
            if not (1.0 <= float(k) <= 100.0):
                raise ValueError(f"--speeds: {k!r} must be a number in [1, 100]")

    def time_scale(self, speed: float) -> float:
        """Return the duration and amplitude factor of the calibrated references at ×``speed``."""
        return quick_time_scale(speed) if self.quick else 1.0


def quick_time_scale(speed: float) -> float:
    """Return the ``--quick`` time scale at ×``speed``: ``min(1, speed * QUICK_TIME_SCALE)``."""
    return min(1.0, float(speed) * QUICK_TIME_SCALE)


@dataclass
class Layout:
    """The runs of one reference: every plant set's noisy and noise-free runs."""

    plants: list[StageParams]
    seeds: list[int]
    sets: dict[str, tuple[slice, slice]]  # plant set -> (noisy runs, noise-free runs)
    plant_seeds: list[int] | None


def noise_free(p: StageParams) -> StageParams:
    """Return ``p`` with sensor noise and ADC off (the noise-free copy of a run)."""
    return p.replace(sensor_noise=False, quantization=False)


def run_layout(cfg: ScoreboardConfig) -> Layout:
    """Return the runs of one reference: nominal noise seeds, test plants, noise-free copies."""
    nominal = StageParams() if cfg.nominal is None else cfg.nominal
    seeds = list(cfg.noise_seeds) if cfg.noise_seeds is not None else (
        [TEST_NOISE_SEEDS[0]] if cfg.quick else list(TEST_NOISE_SEEDS))
    if not seeds:
        raise ValueError("no nominal noise seeds")
    plants: list[StageParams] = [nominal] * len(seeds) + [noise_free(nominal)]
    run_seeds = [int(s) for s in seeds] + [0]
    sets = {"nominal": (slice(0, len(seeds)), slice(len(seeds), len(seeds) + 1))}
    plant_seeds: list[int] | None = None
    if not cfg.nominal_only:
        if cfg.plants is not None:
            tp = list(cfg.plants)
        else:
            plant_seeds = list(TEST_PLANT_SEEDS)[:QUICK_TEST_PLANTS if cfg.quick else None]
            tp = test_plants(nominal=nominal, seeds=plant_seeds)
        if tp:
            a = len(plants)
            plants += tp + [noise_free(p) for p in tp]
            run_seeds += [TEST_PLANT_NOISE_SEED] * (2 * len(tp))
            sets["test"] = (slice(a, a + len(tp)), slice(a + len(tp), a + 2 * len(tp)))
    return Layout(plants, run_seeds, sets, plant_seeds)


@dataclass(frozen=True)
class Case:
    """One reference at one speed."""

    label: str
    speed: float
    reference: Reference


def _label(spec: str | Reference, taken: list[str]) -> str:
    if isinstance(spec, Reference):
        name = spec.name
    elif str(spec).lower().endswith(".csv"):
        stem = Path(spec).stem
        name = f"csv:{stem}" if stem in TEST_REFERENCES else stem
    else:
        name = str(spec)
    return unique_name(name, taken)


def run_cases(cfg: ScoreboardConfig, cal: dict[str, Any], dt: float) -> list[Case]:
    """Build every (reference, speed) of the run, calibrated names at every speed."""
    out: list[Case] = []
    taken: list[str] = []
    for spec in cfg.references:
        label = _label(spec, taken)
        taken.append(label)
        if isinstance(spec, Reference):
            out.append(Case(label, 1.0, spec))
        elif str(spec) in cal["references"]:
            out += [Case(label, float(k), calibrated_reference(
                str(spec), cal, speed=float(k), time_scale=cfg.time_scale(k), dt=dt))
                for k in cfg.speeds]
        else:
            try:
                out.append(Case(label, 1.0, load_reference(spec, dt_out=dt)))
            except (ValueError, FileNotFoundError) as exc:
                raise ValueError(f"--references: {exc}") from None
    return out


def prepare(cfg: ScoreboardConfig) -> tuple[dict[str, Any], list[Case], Layout]:
    """Return the calibration, the cases and the layout of ``cfg``."""
    cal = load_calibration(cfg.calibration)
    return cal, run_cases(cfg, cal, float(StageParams().dt)), run_layout(cfg)

