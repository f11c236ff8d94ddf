"""The ILC entry: iterative learning control over a base controller (:mod:`baselines.ilc`).

A reference row, not an entry under test: it learns on the test trajectory
itself (docs/model.md §7).
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from baselines import Controller, make_controller
from baselines.gains_file import DEFAULT_GAINS, default_gains_path
from ztt.scoreboard.entries import (
    BASELINES,
    Entry,
    MissingDefaultError,
    RunMetrics,
    read_gains,
    runs_by_reference,
)
from ztt_env import StageParams
from ztt_env.params import DEFAULT_DT
from ztt_env.protocol import ilc_training_seeds
from ztt_env.references import Reference

#: Default learning trials of an ILC entry (after its base trial).
ILC_TRIALS = 10
#: Speeds an ILC entry learns at unless ``--ilc-speeds`` says otherwise: not ×1, where
#: ILC leaves the tuned base's error at the sensor-noise floor (0.994-1.000 of it, nominal
#: and test plants; ``--ilc-speeds 1``) and costs most (the longest curves).
ILC_SPEEDS: tuple[float, ...] = (5.0, 20.0, 50.0)
#: What ``--ilc-base`` takes: a baseline with the paper's gains, or ``tuned``: SMC-NDO
#: with the shipped tuned gains (``--gains default``).
ILC_BASES: tuple[str, ...] = BASELINES + ("tuned",)
#: The ILC entry's base when ``--ilc-base`` is not given.
DEFAULT_ILC_BASE = "tuned"
#: ``--quick``: at most this many learning trials, and a smaller identification
#: (:data:`ILC_QUICK_DESIGN`): a smoke run of the ILC entry, like the rest of ``--quick``.
ILC_QUICK_TRIALS = 3
#: ``--quick``: the fields of ``baselines.ilc.ILCDesign`` changed from its defaults.
ILC_QUICK_DESIGN: dict[str, int] = {"identification_repeats": 2, "fir_length": 256,
                                    "fir_noncausal": 16}
#: Name of the function of :mod:`baselines.ilc` that an ILC entry calls (see :func:`ilc_entry`).
ILC_FUNCTION = "learn_and_evaluate"


class _ILCRunner:
    """Run ILC over a base controller through ``baselines.ilc.learn_and_evaluate``."""

    def __init__(self, fn: Callable[..., Any], base: Controller, trials: int,
                 design: Any = None) -> None:
        self.fn, self.base, self.trials, self.design = fn, base, int(trials), design

    def __call__(self, references: Sequence[Reference], plants: Sequence[StageParams],
                 seeds: Sequence[int]) -> RunMetrics:
        n = len(plants)
        train = ilc_training_seeds(n, self.trials)
        parts: list[tuple[list[int], RunMetrics]] = []
        for idx in runs_by_reference(references):
            parts.append((idx, RunMetrics.of(
                self.fn(references[idx[0]], self.base, [plants[i] for i in idx],
                        [int(seeds[i]) for i in idx], trials=self.trials,
                        training_seeds=train[idx],
                        **({} if self.design is None else {"design": self.design})),
                len(idx))))
        if len(parts) == 1 and parts[0][0] == list(range(n)):
            return parts[0][1]
        out = {k: np.zeros((n, 3)) for k in ("rmse_true", "rmse_measured")}
        trial = np.full((n, self.trials + 1, 3), np.nan)
        ints = {k: np.zeros(n, dtype=np.int64) for k in ("sat", "probe", "run", "kept")}
        div = np.zeros(n, dtype=bool)
        for idx, res in parts:
            out["rmse_true"][idx], out["rmse_measured"][idx] = res.rmse_true, res.rmse_measured
            ints["sat"][idx], ints["probe"][idx] = res.saturation_count, res.probe_out_count
            div[idx] = res.diverged
            if res.trial_rmse_measured is not None:
                trial[idx] = res.trial_rmse_measured
            if res.trials_run is not None and res.kept_trial is not None:
                ints["run"][idx], ints["kept"][idx] = res.trials_run, res.kept_trial
        return RunMetrics(out["rmse_true"], out["rmse_measured"], ints["sat"], ints["probe"],
                          div, trial, ints["run"], ints["kept"])


def check_ilc_args(base: str, trials: int) -> None:
    """Raise a ``ValueError`` naming ``--ilc-base`` or ``--ilc-trials`` on a bad value."""
    if base not in ILC_BASES:
        raise ValueError(f"--ilc-base: unknown base {base!r}; allowed: {', '.join(ILC_BASES)}")
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ValueError(f"--ilc-trials: {trials!r} must be an integer >= 1")


def ilc_entry(base: str = DEFAULT_ILC_BASE, trials: int = ILC_TRIALS,
              dt: float = DEFAULT_DT, *, quick: bool = False,
              speeds: Sequence[float] | None = ILC_SPEEDS) -> Entry:
    """Return the ILC entry over ``base``, if :mod:`baselines.ilc` is there.

    The ILC module provides::

        learn_and_evaluate(reference, controller, plants, seeds, *, trials,
                           training_seeds) -> ILCBatchResult

    which, for one reference and each run ``i`` (``plants[i]``, evaluation
    noise seed ``seeds[i]``), learns a feed-forward over ``controller`` in
    ``trials`` trials after a base trial on ``plants[i]`` with the noise seeds
    ``training_seeds[i]`` (shape (n_runs, trials + 1), from
    :func:`ilc_training_seeds`; never an evaluation seed), then runs the
    learned feed-forward once with noise seed ``seeds[i]`` and returns the
    metrics of those runs (arrays of ``n_runs``) and, per run, the measured
    RMSE of every trial (``trial_rmse_measured``, (n_runs, trials + 1, 3)).
    Runs that share a plant learn once (docs/ilc.md, "On many plants").

    Parameters
    ----------
    base : {"tuned", "pid", "smc", "smc_ndo"}
        ``tuned``: SMC-NDO with the shipped tuned gains
        (:func:`baselines.gains_file.default_gains_path`); a baseline name:
        that controller with the paper's gains.
    trials : int
        Learning trials per plant, >= 1.
    dt : float
        Sample period [s].
    quick : bool
        For ``--quick``: at most :data:`ILC_QUICK_TRIALS` trials and the
        smaller identification of :data:`ILC_QUICK_DESIGN` (passed as
        ``design=``).
    speeds : sequence of float or None
        The speeds the entry learns and is reported at (default
        :data:`ILC_SPEEDS`; None: every speed of the run).

    Returns
    -------
    Entry
        Kind ``"ilc"``, named ``ilc-<base>`` (``ilc-tuned-smc_ndo`` over the
        tuned gains).

    Raises
    ------
    MissingDefaultError
        :mod:`baselines.ilc` is not importable or lacks ``learn_and_evaluate``,
        or ``base`` is ``tuned`` and no tuned-gains file is shipped.
    ValueError
        An unknown base or ``trials < 1``.
    """
    check_ilc_args(base, trials)
    try:
        spec = importlib.util.find_spec("baselines.ilc")
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        raise MissingDefaultError("ilc: baselines.ilc is not in this version; the ILC entry "
                                  "is skipped")
    mod = importlib.import_module("baselines.ilc")
    fn = getattr(mod, ILC_FUNCTION, None)
    if not callable(fn):
        raise MissingDefaultError(f"ilc: baselines.ilc has no {ILC_FUNCTION}(); the ILC entry "
                                  "is skipped")
    ctrl, gains, gains_file, name = base, None, None, f"ilc-{base}"
    if base == "tuned":
        if not default_gains_path().is_file():
            raise MissingDefaultError("ilc: no tuned gains are shipped; the ILC entry over "
                                      "them is skipped")
        ctrl, gains_file, name = "smc_ndo", DEFAULT_GAINS, "ilc-tuned-smc_ndo"
        gains = read_gains(DEFAULT_GAINS)["smc_ndo"]
    design = None
    if quick:
        trials = min(int(trials), ILC_QUICK_TRIALS)
        design = mod.ILCDesign(**ILC_QUICK_DESIGN)
    return Entry(name=name, kind="ilc", controller=ctrl, gains=gains, gains_file=gains_file,
                 ilc_base=base, trials=int(trials), ilc_design="quick" if quick else "default",
                 speeds=None if speeds is None else tuple(float(k) for k in speeds),
                 runner=_ILCRunner(fn, make_controller(ctrl, gains, dt=dt), trials, design))

