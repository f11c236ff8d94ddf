"""The twin entry: identify each plant, plan each reference in its twin, run the plan.

An entry under test (docs/model.md §7, "Identification"): on each plant it is judged on,
it runs one identification experiment (``ztt identify``'s default design, its own noise
seed :data:`~ztt_env.protocol.TWIN_EXPERIMENT_SEED`, never a test seed, never a test
trajectory), fits a twin to what the probes measured, learns a feed-forward for the test
reference in that twin (:func:`baselines.plan.plan_feedforwards`: every trial in
simulation, all plants' twins in one batch), and then runs the base with the plan on the
plant with the test seeds. A twin depends on the plant and the experiment's seed, not on
the reference, so twins are cached on disk (:func:`twin_cache_dir`) and a second run fits
none.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

try:
    import fcntl
except ImportError:  # not POSIX (see _locked)
    fcntl = None  # type: ignore[assignment]

import ztt_env.twin
from baselines import Controller, make_controller
from baselines.gains_file import DEFAULT_GAINS, default_gains_path
from ztt.scoreboard.entries import (
    Entry,
    MissingDefaultError,
    RunMetrics,
    read_gains,
    runs_by_reference,
)
from ztt.scoreboard.ilc_entry import ILC_SPEEDS
from ztt_env import StageParams, __version__
from ztt_env.files import write_json_atomic
from ztt_env.params import DEFAULT_DT
from ztt_env.plant import simulate_open_loop
from ztt_env.protocol import TWIN_EXPERIMENT_SEED
from ztt_env.references import Reference
from ztt_env.twin.design import DEFAULT_DURATION_S, DURATION_RANGE_S, design_experiment
from ztt_env.twin.identify import identify
from ztt_env.twin.records import Record, volts_to_effort

__all__ = ["twin_entry", "twin_of", "twin_cached", "twin_cache_dir", "TWIN_SPEEDS"]

#: Hash of the twin package's source (the design and the fit), part of a cached twin's key.
_TWIN_SOURCE = hashlib.sha256(b"".join(
    p.read_bytes() for p in sorted(Path(ztt_env.twin.__file__).parent.glob("*.py")))).hexdigest()
#: Speeds the twin entry runs at by default: the ILC row's.
TWIN_SPEEDS: tuple[float, ...] = ILC_SPEEDS


def twin_cache_dir() -> Path:
    """Return where fitted twins are kept: ``$ZTT_TWIN_CACHE`` or ``~/.cache/ztt/twins``."""
    env = os.environ.get("ZTT_TWIN_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "ztt" / "twins"


def _parent(p: StageParams) -> StageParams:
    """Return the plant a run's plant stands for: a noise-free copy's noisy original."""
    return p.replace(sensor_noise=True, quantization=True)


def _twin_path(plant: StageParams, duration: float, seed: int) -> Path:
    """Return where the twin of ``plant`` is cached (its key: see :func:`twin_of`)."""
    key = hashlib.sha256(json.dumps([plant.to_dict(), duration, seed, __version__,
                                     _TWIN_SOURCE], sort_keys=True).encode()).hexdigest()[:24]
    return twin_cache_dir() / f"{key}.json"


def twin_cached(plant: StageParams, duration: float = DEFAULT_DURATION_S,
                seed: int = TWIN_EXPERIMENT_SEED) -> bool:
    """Return whether :func:`twin_of` of ``plant`` is on disk (no fit to run)."""
    return _twin_path(_parent(plant), duration, seed).is_file()


def twin_of(plant: StageParams, duration: float = DEFAULT_DURATION_S,
            seed: int = TWIN_EXPERIMENT_SEED) -> StageParams:
    """Return the twin ``ztt identify`` fits to the default experiment played on ``plant``.

    Cached on disk by the plant, the experiment, the package version and the source of
    :mod:`ztt_env.twin` (a changed design or fit fits anew).
    """
    path = _twin_path(plant, duration, seed)
    if path.is_file():
        return StageParams.from_file(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _locked(path.with_suffix(".lock")):  # the learned entries' processes fit once
        if path.is_file():
            return StageParams.from_file(path)
        exp = design_experiment(duration, seed=0, params=plant)
        res = simulate_open_loop(volts_to_effort(exp.volts, plant), plant, seed=seed)
        # the fit's template is the paper's stage, as for a user: it knows nothing of it
        twin = identify(Record(t=exp.t, volts=exp.volts, pose=res.q_meas[0])).twin
        write_json_atomic(path, twin.to_dict())
    return twin


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on the file ``path`` (POSIX ``flock``; elsewhere no lock)."""
    if fcntl is None:  # not POSIX: two processes may fit the same twin, both correctly
        yield
        return
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class _TwinRunner:
    """Identify, plan and run, per plant of a case (see the module docstring)."""

    def __init__(self, base: Controller, duration: float) -> None:
        self.base, self.duration = base, float(duration)

    @property
    def plan(self) -> Any:
        """Return :mod:`baselines.plan`, imported when the entry runs.

        It pulls the ILC and scipy.signal, and the runner goes to a learned entries'
        process by pickle, which a module does not.
        """
        return importlib.import_module("baselines.plan")

    def cold_fits(self, plants: Sequence[StageParams]) -> int:
        """Return how many of ``plants``' twins are not cached (a fit each)."""
        return sum(not twin_cached(p, self.duration) for p in {_parent(q) for q in plants})

    def __call__(self, references: Sequence[Reference], plants: Sequence[StageParams],
                 seeds: Sequence[int]) -> RunMetrics:
        n = len(plants)
        out = {k: np.zeros((n, 3)) for k in ("rmse_true", "rmse_measured")}
        sat, probe = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
        div = np.zeros(n, dtype=bool)
        twins: dict[StageParams, StageParams] = {}
        for idx in runs_by_reference(references):
            ref = references[idx[0]]
            # one plan per plant a run stands for, learned in its twin with the others
            parents = list(dict.fromkeys(_parent(plants[i]) for i in idx))
            for p in parents:
                if p not in twins:
                    twins[p] = twin_of(p, self.duration)
            plans = dict(zip(parents, self.plan.plan_feedforwards(
                ref, self.base, [twins[p] for p in parents]), strict=True))
            res = self.plan.run_planned_batch(
                ref, self.base, [plants[i] for i in idx], [int(seeds[i]) for i in idx],
                [plans[_parent(plants[i])] for i in idx])
            out["rmse_true"][idx], out["rmse_measured"][idx] = res.rmse_true, res.rmse_measured
            sat[idx], probe[idx], div[idx] = (res.saturation_count, res.probe_out_count,
                                              res.diverged)
        rt = np.where(div[:, None], np.inf, out["rmse_true"])
        rm = np.where(div[:, None], np.inf, out["rmse_measured"])
        return RunMetrics(rt, rm, sat, probe, div)


def twin_entry(quick: bool = False, speeds: Sequence[float] | None = TWIN_SPEEDS,
               dt: float = DEFAULT_DT) -> Entry:
    """Return the twin entry over SMC-NDO with the shipped tuned gains.

    Parameters
    ----------
    quick : bool
        For ``--quick``: the shortest identification experiment.
    speeds : sequence of float or None
        The speeds it runs at (default :data:`TWIN_SPEEDS`; None: every speed of the run).
    dt : float
        Sample period [s].

    Raises
    ------
    MissingDefaultError
        No tuned gains are shipped.
    """
    if not default_gains_path().is_file():
        raise MissingDefaultError("twin: no tuned gains are shipped; the twin entry is skipped")
    gains = read_gains(DEFAULT_GAINS)["smc_ndo"]
    duration = DURATION_RANGE_S[0] if quick else DEFAULT_DURATION_S
    return Entry(name="twin-tuned-smc_ndo", kind="twin", controller="smc_ndo", gains=gains,
                 gains_file=DEFAULT_GAINS,
                 speeds=None if speeds is None else tuple(float(k) for k in speeds),
                 runner=_TwinRunner(make_controller("smc_ndo", gains, dt=dt), duration))
