"""``ztt scoreboard``: every entry on the test protocol of docs/model.md §7, in one table.

Entries are the paper's three baselines (``pid``, ``smc``, ``smc_ndo`` with
the Table 2 gains), tuned gains (kind ``"tuned"``, from a gains file),
residual agents (kind ``"agent"``) and iterative learning control over a base
controller (kind ``"ilc"``, a reference row that learns on the test
trajectory itself). Each runs every test reference at every speed on two
plant sets:

- ``nominal``: the nominal plant with the noise seeds
  :data:`~ztt_env.protocol.TEST_NOISE_SEEDS` (mean over the seeds);
- ``test``: the randomised plants of :func:`~ztt_env.protocol.test_plants`,
  noise seed 0 (mean and worst over the plants).

Per cell (entry × reference × speed × plant set): true- and measured-pose
RMSE per axis [µm, µrad]; the ratio to SMC-NDO with the paper's gains (per
axis, the mean over the cell's runs of the per-run ratio on the same plant
and noise seed); saturated samples, probe-out samples and divergences; and
the same entry's true-pose RMSE with sensor noise and ADC off
(``params.replace(sensor_noise=False, quantization=False)``): the part of the
error that is not the sensor's.

The controller entries of a reference and speed (baselines and tuned gains,
on both plant sets, noisy and noise-free) run in one
:func:`baselines.evaluate.evaluate` call. Agent and ILC entries run through a
:class:`Runner`: per run, a reference, a plant and a noise seed in; metrics
out. :func:`run_scoreboard` returns the ``scoreboard.json`` content;
:func:`write_scoreboard` writes it with ``scoreboard.md`` and
``scoreboard.png``.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from baselines import Controller, make_controller
from baselines.evaluate import evaluate
from baselines.gains_file import DEFAULT_GAINS, default_gains_path
from baselines.gains_file import read_gains as read_gains_any
from ztt.experiments.agent_rows import check_agent_paths
from ztt.experiments.ilc_figure import write_ilc_figures
from ztt.experiments.scoreboard_figure import write_figure
from ztt_env import StageParams, __version__
from ztt_env.calibration import calibrated_reference, load_calibration
from ztt_env.console import Progress, log_stderr
from ztt_env.files import write_text_atomic
from ztt_env.metrics import DISPLAY_UNITS
from ztt_env.paper import AXES
from ztt_env.protocol import (
    TEST_NOISE_SEEDS,
    TEST_PLANT_SEEDS,
    TEST_REFERENCES,
    TEST_SPEEDS,
    test_plants,
)
from ztt_env.references import Reference, load_reference
from ztt_env.score import cell_ratio, score

__all__ = [
    "BASELINES", "KINDS", "SELECTORS", "PLANT_SETS", "QUICK_TIME_SCALE", "quick_time_scale",
    "QUICK_TEST_PLANTS",
    "NOISE_FLOOR_RATIO", "ILC_TRIALS", "ILC_SPEEDS", "ILC_BASES", "DEFAULT_ILC_BASE",
    "ILC_TRAINING_SEED_BASE",
    "ILC_QUICK_TRIALS", "ILC_QUICK_DESIGN", "TEST_PLANT_NOISE_SEED",
    "Entry", "Runner", "RunMetrics", "ScoreboardConfig", "MissingDefaultError",
    "baseline_entry", "tuned_entries", "agent_entries", "base_entries", "tuned_comparison",
    "policy_entry",
    "ilc_entry", "ilc_training_seeds",
    "read_gains", "parse_entries", "parse_speeds", "parse_references", "default_entries",
    "estimate_seconds", "plan_text", "run_scoreboard", "scoreboard_markdown", "summary_text",
    "timing_text",
    "write_scoreboard", "run_and_report",
]

#: The paper's baselines, by ztt controller name.
BASELINES: tuple[str, ...] = ("pid", "smc", "smc_ndo")
#: Entry kinds.
KINDS: tuple[str, ...] = ("baseline", "tuned", "agent", "ilc")
#: What ``--entries`` selects: a baseline by name, or every entry of a kind.
SELECTORS: tuple[str, ...] = BASELINES + ("tuned", "agent", "ilc")
#: Plant sets of a cell.
PLANT_SETS: tuple[str, ...] = ("nominal", "test")
#: ``--quick`` traces each calibrated reference at ×1 over this fraction of its duration
#: and amplitudes (the same speed; lead-in and dwell keep their length); at ×k over
#: ``min(1, k * QUICK_TIME_SCALE)`` (:func:`quick_time_scale`), so that every speed's path
#: lasts as long as the ×1 one (the logo's strokes need a few ms each).
QUICK_TIME_SCALE = 0.015
#: ``--quick`` runs the nominal plant with noise seed 0 only and this many test plants.
QUICK_TEST_PLANTS = 2
#: Noise-free over noisy true-pose RMSE (mean over axes) below which a cell is at the
#: sensor-noise floor: most of its error is the sensor's.
NOISE_FLOOR_RATIO = 0.5
#: Sensor-noise seed of every run on a randomised test plant.
TEST_PLANT_NOISE_SEED = 0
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
#: First training noise seed of ILC learning; no evaluation or calibration seed is as large.
ILC_TRAINING_SEED_BASE = 7_000_000
#: Name of the function of :mod:`baselines.ilc` that an ILC entry calls (see :func:`ilc_entry`).
ILC_FUNCTION = "learn_and_evaluate"

_UNIT = 1e6  # SI -> µm / µrad
#: Bytes of the residuals one agent call may hold (runs × samples × 3 float64): the
#: references and speeds of an agent are grouped into calls up to this.
AGENT_BATCH_BYTES = 1.2e9
# rough rates of this machine class (one core), for the estimate printed before a run
_CONTROLLER_STEPS_PER_S = 8e6   # batched closed-loop plant-steps per second
_AGENT_STEP_S = 4e-4            # one step of the vector env and the policy, any batch size
_AGENT_LOAD_S = 6.0             # import torch and SB3, load an agent
_ILC_IDENT_RUNS = 52            # identification runs of the default ILC design
_ILC_QUICK_IDENT_RUNS = 26      # ... of ILC_QUICK_DESIGN
_ILC_CASE_S = 1.0               # fit and learning filter of one reference
_ILC_STEP_S = 1.6e-7            # one recorded closed-loop step
_ILC_UPDATE_S = 1.5e-6          # one learning update, per sample of the trial
_SPAWN_S = 4.0                  # start the second process, import, load the cached kernels


class MissingDefaultError(ValueError):
    """A ``default`` file (shipped gains, shipped agent, ILC module) is not available."""


# --------------------------------------------------------------------------- entries
@dataclass(frozen=True)
class RunMetrics:
    """Metrics of ``n`` runs (SI units), as a :class:`Runner` returns them.

    :class:`baselines.BatchResult` has these attributes and is accepted as is.

    Attributes
    ----------
    rmse_true, rmse_measured : numpy.ndarray, shape (n, 3)
        True- and measured-pose RMSE per run and axis over the reference proper [m, rad].
    saturation_count, probe_out_count : numpy.ndarray of int, shape (n,)
        Samples with an amplifier clipped / a probe out of its range.
    diverged : numpy.ndarray of bool, shape (n,)
        The run left the divergence guard; its RMSE is set to ``inf``.
    trial_rmse_measured : numpy.ndarray, shape (n, trials + 1, 3), optional
        ILC: per run, the measured-pose RMSE of each learning trial of the
        plant it learned on [m, rad] (row 0: the base alone; NaN: not run).
    trials_run, kept_trial : numpy.ndarray of int, shape (n,), optional
        ILC: learning trials that plant passed, and the trial it plays.
    """

    rmse_true: np.ndarray
    rmse_measured: np.ndarray
    saturation_count: np.ndarray
    probe_out_count: np.ndarray
    diverged: np.ndarray
    trial_rmse_measured: np.ndarray | None = None
    trials_run: np.ndarray | None = None
    kept_trial: np.ndarray | None = None

    @classmethod
    def of(cls, result: Any, n: int) -> RunMetrics:
        """Copy ``result`` (any object with the five attributes) and check its shapes.

        Parameters
        ----------
        result : RunMetrics, baselines.BatchResult or alike
        n : int
            Number of runs expected.

        Returns
        -------
        RunMetrics
            The RMSEs of diverged runs set to ``inf`` (the rule of
            :func:`baselines.evaluate.evaluate`).
        """
        div = np.asarray(result.diverged, dtype=bool).reshape(-1)
        rt = np.array(result.rmse_true, dtype=float)
        rm = np.array(result.rmse_measured, dtype=float)
        sat = np.asarray(result.saturation_count, dtype=np.int64).reshape(-1)
        probe = np.asarray(result.probe_out_count, dtype=np.int64).reshape(-1)
        if rt.shape != (n, 3) or rm.shape != (n, 3) or sat.shape != (n,) or probe.shape != (
                n,) or div.shape != (n,):
            raise ValueError(f"a runner returned metrics of shapes {rt.shape}, {rm.shape}, "
                             f"{sat.shape}, {probe.shape}, {div.shape}; expected ({n}, 3) "
                             f"and ({n},)")
        rt[div] = np.inf
        rm[div] = np.inf
        trial = getattr(result, "trial_rmse_measured", None)
        extra: dict[str, np.ndarray | None] = {}
        if trial is not None:
            trial = np.array(trial, dtype=float)
            if trial.ndim != 3 or trial.shape[0] != n or trial.shape[2] != 3:
                raise ValueError(f"a runner returned trial_rmse_measured of shape {trial.shape}; "
                                 f"expected ({n}, trials + 1, 3)")
            extra = {"trial_rmse_measured": trial}
            for k in ("trials_run", "kept_trial"):
                v = getattr(result, k, None)
                extra[k] = None if v is None else np.asarray(v, dtype=np.int64).reshape(n)
        return cls(rt, rm, sat, probe, div, **extra)

    def take(self, idx: slice | np.ndarray) -> RunMetrics:
        """Return the runs ``idx``."""
        def part(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[idx]

        return RunMetrics(self.rmse_true[idx], self.rmse_measured[idx],
                          self.saturation_count[idx], self.probe_out_count[idx],
                          self.diverged[idx], part(self.trial_rmse_measured),
                          part(self.trials_run), part(self.kept_trial))


class Runner(Protocol):
    """How an entry that is not a gain set (an agent, ILC) runs.

    Run ``i`` tracks ``references[i]`` on ``plants[i]`` with the sensor-noise
    seed ``seeds[i]`` (the seed of :func:`baselines.simulate`, so that the same
    run of a controller entry sees the same noise). The lists have one length.
    """

    def __call__(self, references: Sequence[Reference], plants: Sequence[StageParams],
                 seeds: Sequence[int]) -> Any:
        """Run every run; return a :class:`RunMetrics` or :class:`baselines.BatchResult`."""
        ...


@dataclass(frozen=True)
class Entry:
    """One row of the scoreboard.

    Parameters
    ----------
    name : str
        Label in the tables (unique within a run).
    kind : {"baseline", "tuned", "agent", "ilc"}
    controller : {"pid", "smc", "smc_ndo"}
        The base controller.
    gains : dict, optional
        The base controller's gains; None: the paper's Table 2.
    gains_file : str, optional
        Where ``gains`` came from (recorded only).
    agent_dir : str, optional
        The agent's directory (``"default"``: the shipped one).
    ilc_base : str, optional
        ILC: the base controller the feed-forward is learned over.
    trials : int, optional
        ILC: learning trials per plant.
    ilc_design : str, optional
        ILC: ``"default"`` (``baselines.ilc.ILCDesign()``) or ``"quick"``.
    speeds : tuple of float, optional
        The speeds the entry runs at (None: every speed of the run).
    runner : Runner, optional
        How an agent or ILC entry runs; None for a gain set (run by
        :func:`baselines.evaluate.evaluate`).
    batch_runs : bool
        The runner gains from many runs per call (an agent: one vector env),
        so several references and speeds are given to it at once.
    policy : dict, optional
        An agent entry of a policy given in Python (:func:`policy_entry`):
        what it is (``source``, ``type``) and the env settings it runs with;
        recorded in ``scoreboard.json``.
    """

    name: str
    kind: str
    controller: str
    gains: Mapping[str, Any] | None = None
    gains_file: str | None = None
    agent_dir: str | None = None
    ilc_base: str | None = None
    trials: int | None = None
    ilc_design: str | None = None
    speeds: tuple[float, ...] | None = None
    runner: Runner | None = field(default=None, compare=False, repr=False)
    batch_runs: bool = False
    policy: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"entry kind {self.kind!r}; allowed: {list(KINDS)}")
        if self.controller not in BASELINES:
            raise ValueError(f"entry {self.name!r}: controller {self.controller!r}; allowed: "
                             f"{list(BASELINES)}")
        if self.kind in ("agent", "ilc") and self.runner is None:
            raise ValueError(f"entry {self.name!r} of kind {self.kind!r} needs a runner")

    def make_controller(self, dt: float) -> Controller:
        """Build the (base) controller with its gains, sample period ``dt`` [s]."""
        return make_controller(self.controller, dict(self.gains) if self.gains else None,
                               dt=dt)

    @property
    def is_paper_smc_ndo(self) -> bool:
        """Whether this is SMC-NDO with the paper's gains (the ratios' denominator)."""
        return self.runner is None and self.controller == "smc_ndo" and self.gains is None

    def to_dict(self) -> dict[str, Any]:
        """Return the ``entries`` record of ``scoreboard.json``."""
        d: dict[str, Any] = {"name": self.name, "kind": self.kind,
                             "controller": self.controller,
                             "gains": None if self.gains is None else dict(self.gains)}
        if self.gains_file is not None:
            d["gains_file"] = self.gains_file
        if self.kind == "agent":
            d["agent_dir"] = self.agent_dir
        if self.policy is not None:
            d["policy"] = dict(self.policy)
        if self.kind == "ilc":
            d["ilc_base"] = self.ilc_base
            d["trials"] = self.trials
            d["design"] = self.ilc_design
        if self.speeds is not None:
            d["speeds"] = [float(k) for k in self.speeds]
        return d

    def runs_at(self, speed: float) -> bool:
        """Whether the entry runs at ``speed`` (an ILC entry: its :attr:`speeds`; else all)."""
        return self.speeds is None or any(abs(float(speed) - k) < 1e-9 for k in self.speeds)


def baseline_entry(name: str) -> Entry:
    """Return the baseline entry ``name`` (``pid``, ``smc``, ``smc_ndo``; paper gains)."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; allowed: {list(BASELINES)}")
    return Entry(name=name, kind="baseline", controller=name)


def read_gains(spec: str | Path) -> dict[str, dict[str, Any]]:
    """Read a gains file (:func:`baselines.gains_file.read_gains`); ``"default"``: the shipped one.

    Parameters
    ----------
    spec : str or Path
        A ``ztt tune`` / ``ztt bench --gains`` JSON file, or ``"default"``
        (the shipped tuned SMC-NDO gains).

    Returns
    -------
    dict
        Gains per controller name, e.g. ``{"smc_ndo": {"lambda_p": ...}}``.

    Raises
    ------
    ValueError
        A missing file, bad JSON, an unknown controller or an invalid gain.
    """
    return {k: g.to_dict() for k, g in read_gains_any(spec).items()}


def tuned_entries(specs: Sequence[str], taken: Sequence[str] = ()) -> list[Entry]:
    """Return the tuned entries of ``--gains`` specs: one per controller in each file.

    Parameters
    ----------
    specs : sequence of str
        Gains files or ``"default"``.
    taken : sequence of str
        Names already used; a repeated name gets ``#2``, ``#3``.

    Returns
    -------
    list of Entry
        Named ``tuned-<controller>``.

    Raises
    ------
    ValueError, FileNotFoundError
        As :func:`read_gains`, the message naming ``--gains``.
    """
    out: list[Entry] = []
    names = list(taken)
    for spec in specs:
        if str(spec) == DEFAULT_GAINS and not default_gains_path().is_file():
            raise MissingDefaultError("--gains default: no tuned-gains file is shipped with "
                                      "this install; give --gains FILE (a ztt tune gains.json)")
        try:
            found = read_gains(spec)
        except ValueError as exc:
            raise ValueError(f"--gains: {exc}") from None
        if not found:
            raise ValueError(f"--gains {str(spec)!r}: the file holds no gains")
        for ctrl in BASELINES:
            if ctrl in found:
                e = Entry(name=_unique(f"tuned-{ctrl}", names), kind="tuned", controller=ctrl,
                          gains=dict(found[ctrl]), gains_file=str(spec))
                names.append(e.name)
                out.append(e)
    return out


def tuned_comparison(controller: str, specs: Sequence[str]) -> list[Entry]:
    """Return the entries of ``ztt compare``: paper against tuned gains of ``controller``.

    Parameters
    ----------
    controller : {"pid", "smc", "smc_ndo"}
    specs : sequence of str
        Gains files (or ``"default"``), each holding gains of ``controller``.

    Returns
    -------
    list of Entry
        The baseline of ``controller`` (and ``smc_ndo``, the ratios' reference),
        then one tuned entry per file.

    Raises
    ------
    ValueError
        An unknown controller, or a file without its gains.
    """
    ctrl = str(controller).lower().replace("-", "_")
    if ctrl not in BASELINES:
        raise ValueError(f"--controller: unknown controller {controller!r}; allowed: "
                         f"{list(BASELINES)}")
    out = [baseline_entry(c) for c in BASELINES if c in (ctrl, "smc_ndo")]
    for spec in specs:
        found = [e for e in tuned_entries([spec], [e.name for e in out])]
        mine = [e for e in found if e.controller == ctrl]
        if not mine:
            raise ValueError(f"--gains {str(spec)!r} has no gains for {ctrl!r}; it has "
                             f"{', '.join(sorted(e.controller for e in found))}")
        out += mine
    return out


def _unique(name: str, taken: Sequence[str]) -> str:
    label, k = name, 2
    while label in taken:
        label, k = f"{name}#{k}", k + 1
    return label


class _AgentRunner:
    """Run a residual agent (:func:`agents.rollout.simulate_agent_batch`)."""

    def __init__(self, agent: Any) -> None:
        self.agent = agent
        #: A linear agent's law runs in the compiled loop, at the controllers' speed.
        self.compiled = getattr(agent, "law", None) is not None

    def __call__(self, references: Sequence[Reference], plants: Sequence[StageParams],
                 seeds: Sequence[int]) -> Any:
        from agents.rollout import simulate_agent_batch

        return simulate_agent_batch(self.agent, list(references), list(plants),
                                    [int(s) for s in seeds])


def agent_entries(specs: Sequence[str], taken: Sequence[str] = ()) -> list[Entry]:
    """Load the agents of ``--agent`` specs (imports agents, SB3 and torch).

    Parameters
    ----------
    specs : sequence of str
        Agent directories (``ztt train``'s ``--out``) or ``"default"``.
    taken : sequence of str
        Names already used.

    Returns
    -------
    list of Entry
        Named after the agent (e.g. ``smc_ndo+sac``), with its base controller and gains.

    Raises
    ------
    ValueError
        The ``rl`` extra is missing, a directory is not an agent's, or the
        agent cannot be loaded (the message names ``--agent``).
    """
    check_agent_paths(list(specs))
    from agents.store import load_agent

    out: list[Entry] = []
    names = list(taken)
    for spec in specs:
        try:
            agent = load_agent(spec)
        except ValueError as exc:
            raise ValueError(f"--agent: {exc}") from None
        cfg = agent.config
        e = Entry(name=_unique(agent.name, names), kind="agent", controller=cfg.base,
                  gains=None if cfg.gains is None else dict(cfg.gains),
                  gains_file=cfg.gains_file, agent_dir=str(spec), runner=_AgentRunner(agent),
                  batch_runs=True)
        names.append(e.name)
        out.append(e)
    return out


class _PolicyRunner:
    """Run a policy ``obs -> action`` over its base (``agents.rollout.simulate_policy_batch``)."""

    def __init__(self, act: Callable[[np.ndarray], Any], base: Controller,
                 env_kwargs: dict[str, Any]) -> None:
        self.act, self.base, self.env_kwargs = act, base, env_kwargs

    def __call__(self, references: Sequence[Reference], plants: Sequence[StageParams],
                 seeds: Sequence[int]) -> Any:
        from agents.rollout import simulate_policy_batch  # agents: in a function, as below

        return simulate_policy_batch(self.act, self.base, list(references), list(plants),
                                     [int(s) for s in seeds], env_kwargs=self.env_kwargs)


def _json_value(v: Any) -> Any:
    """``v`` as JSON holds it (tuples and arrays as lists, numbers as floats)."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_json_value(x) for x in v]
    if isinstance(v, (np.integer, np.floating)):
        return v.item()
    return v


def policy_entry(policy: Any, *, name: str, base_controller: str = "smc_ndo",
                 gains: Mapping[str, Any] | None = None,
                 env_kwargs: Mapping[str, Any] | None = None) -> Entry:
    """Return a scoreboard entry of your own policy over its base controller.

    The policy acts on ``ZTTStage-v2``'s observation and its action (times
    ``residual_scale``) is added to the base's effort, as in training. Each
    runner call steps every run of the cells it is given in one native vector
    env, with one policy call per agent step for all of them; the residuals
    it applied are replayed through :func:`baselines.simulate`, as an agent's
    are, so its cells are comparable with every other entry's.

    Parameters
    ----------
    policy : callable or SB3 model
        ``obs`` (n_envs, obs_dim) float32 -> actions (n_envs, 3) in [-1, 1]
        (clipped); or an object with SB3's ``predict(obs, deterministic=True)``
        (a trained SAC, TD3 or PPO model), whose deterministic action is used.
    name : str
        The entry's label (unique within a run).
    base_controller : {"pid", "smc", "smc_ndo"}
        The base the policy was trained over.
    gains : mapping, optional
        The base's gains (None: the paper's Table 2).
    env_kwargs : mapping, optional
        The keyword arguments of ``gym.make("ztt_env:ZTTStage-v2", ...)`` the
        policy was trained with: ``residual_scale``, ``control_decimation``
        and ``lookahead`` are used (absent: the env's defaults); the training
        curves, plants and reward (``reference_options``, ``randomize``,
        ``reward_weights``, ...) are accepted and not used.

    Returns
    -------
    Entry
        Kind ``"agent"``; its ``scoreboard.json`` record holds ``policy``:
        ``source`` (``"callable"`` or ``"sb3"``), ``type`` (the function's or
        the object's class's qualified name) and ``env_kwargs``.
        :func:`base_entries` gives its base as an entry of its own.

    Raises
    ------
    ValueError
        A policy that is neither callable nor has ``predict``, an unknown base,
        bad gains or an unknown env keyword argument.
    """
    from agents.rollout import policy_env_kwargs  # ztt imports agents in its functions

    if base_controller not in BASELINES:
        raise ValueError(f"unknown base controller {base_controller!r}; allowed: "
                         f"{', '.join(BASELINES)}")
    if hasattr(policy, "predict"):  # an SB3 model: its deterministic action
        source = "sb3"

        def act(obs: np.ndarray) -> Any:
            return policy.predict(obs, deterministic=True)[0]
    elif callable(policy):
        source, act = "callable", policy
    else:
        raise ValueError(f"policy {type(policy).__name__!r} is neither callable (obs -> "
                         "action) nor an SB3 model (predict)")
    base = make_controller(base_controller, dict(gains) if gains else None)
    kw = policy_env_kwargs(base, dict(env_kwargs or {}))
    kw.pop("base_controller")
    t = policy if hasattr(policy, "__qualname__") else type(policy)  # a function, or a class's
    record = {"source": source, "type": f"{t.__module__}.{t.__qualname__}",
              "env_kwargs": {k: _json_value(v) for k, v in kw.items()}}
    return Entry(name=name, kind="agent", controller=base_controller,
                 gains=None if gains is None else dict(gains),
                 runner=_PolicyRunner(act, base, kw), batch_runs=True, policy=record)


def base_entries(entries: Sequence[Entry], taken: Sequence[str] = ()) -> list[Entry]:
    """Return the base controllers of agent entries as entries of their own.

    An agent over the paper's gains gets the baseline of its controller; over
    other gains, a tuned entry with those gains (``gains_file`` as its config
    records it). One entry per distinct base.

    Parameters
    ----------
    entries : sequence of Entry
        Agent entries (others are ignored).
    taken : sequence of str
        Names already used.

    Returns
    -------
    list of Entry
    """
    out: list[Entry] = []
    names = list(taken)
    for a in entries:
        if a.kind != "agent":
            continue
        if a.gains is None:
            e = baseline_entry(a.controller)
        else:
            e = Entry(name=_unique(f"tuned-{a.controller}", names), kind="tuned",
                      controller=a.controller, gains=dict(a.gains), gains_file=a.gains_file)
        if any(x.controller == e.controller and x.gains == e.gains and x.runner is None
               for x in out) or e.name in names:
            continue
        names.append(e.name)
        out.append(e)
    return out


def ilc_training_seeds(n_runs: int, trials: int) -> np.ndarray:
    """Training noise seeds of ILC learning: run ``i``, trial ``j`` (0 = the base alone).

    Parameters
    ----------
    n_runs, trials : int
        Runs, and learning trials after the base trial.

    Returns
    -------
    numpy.ndarray of int64, shape (n_runs, trials + 1)
        ``ILC_TRAINING_SEED_BASE + i * (trials + 1) + j``: distinct, and none is
        an evaluation seed (:data:`~ztt_env.protocol.TEST_NOISE_SEEDS`, 0) or a
        calibration seed.
    """
    per = int(trials) + 1
    return (ILC_TRAINING_SEED_BASE
            + np.arange(n_runs, dtype=np.int64)[:, None] * per
            + np.arange(per, dtype=np.int64)[None, :])


class _ILCRunner:
    """Run ILC over a base controller through ``baselines.ilc.learn_and_evaluate``."""

    def __init__(self, fn: Callable[..., Any], base: Controller, trials: int,
                 design: Any = None) -> None:
        self.fn, self.base, self.trials, self.design = fn, base, int(trials), design

    def __call__(self, references: Sequence[Reference], plants: Sequence[StageParams],
                 seeds: Sequence[int]) -> RunMetrics:
        n = len(plants)
        train = ilc_training_seeds(n, self.trials)
        by_ref: dict[int, list[int]] = {}
        for i, r in enumerate(references):
            by_ref.setdefault(id(r), []).append(i)
        parts: list[tuple[list[int], RunMetrics]] = []
        for idx in by_ref.values():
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


def _check_ilc_args(base: str, trials: int) -> None:
    if base not in ILC_BASES:
        raise ValueError(f"--ilc-base: unknown base {base!r}; allowed: {', '.join(ILC_BASES)}")
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ValueError(f"--ilc-trials: {trials!r} must be an integer >= 1")


def ilc_entry(base: str = DEFAULT_ILC_BASE, trials: int = ILC_TRIALS,
              dt: float = 1e-4, *, quick: bool = False,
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
    _check_ilc_args(base, trials)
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


# --------------------------------------------------------------------------- parsing
def _items(flag: str, text: str) -> list[str]:
    """Split a comma-separated option value; a one-line ``ValueError`` naming ``flag``."""
    items = [x.strip() for x in str(text).split(",")]
    if not any(items) or not all(items):
        raise ValueError(f"{flag}: {text!r} is not allowed; allowed: a comma-separated list "
                         "with no empty item")
    return items


def parse_entries(text: str) -> list[str]:
    """Parse ``--entries`` (e.g. ``"pid,smc_ndo,tuned"``) into selectors, canonical order.

    Raises
    ------
    ValueError
        On an empty item or an unknown entry.
    """
    items = _items("--entries", text)
    for x in items:
        if x.lower().replace("-", "_") not in SELECTORS:
            raise ValueError(f"--entries: unknown entry {x!r}; allowed: {', '.join(SELECTORS)}")
    keys = {x.lower().replace("-", "_") for x in items}
    return [s for s in SELECTORS if s in keys]


def parse_speeds(text: str, flag: str = "--speeds") -> list[float]:
    """Parse ``--speeds`` (e.g. ``"1,5,20,50"``): numbers in [1, 100], order kept, no repeat.

    Raises
    ------
    ValueError
        On an empty item or an item that is not a number in [1, 100].
    """
    out: list[float] = []
    for x in _items(flag, text):
        try:
            v = float(x)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and 1.0 <= v <= 100.0):
            raise ValueError(f"{flag}: {x!r} is not allowed; allowed: numbers in [1, 100] (×k "
                             "divides the calibrated reference's duration by k)")
        if v not in out:
            out.append(v)
    return out


def parse_references(text: str, calibration: dict[str, Any] | None = None) -> list[str]:
    """Parse ``--references``: calibrated test names and CSV files (each CSV read now).

    Parameters
    ----------
    text : str
        Comma-separated, e.g. ``"star,logo,my_path.csv"``.
    calibration : dict, optional
        The calibration whose references are the names allowed (default the packaged one).

    Returns
    -------
    list of str

    Raises
    ------
    ValueError
        On an empty item, an unknown name, a missing CSV file or a CSV that
        :func:`ztt_env.references.from_csv` refuses (wrong columns, ...).
    """
    cal = load_calibration(None) if calibration is None else calibration
    names = sorted(cal["references"])
    out = []
    for item in _items("--references", text):
        if item in cal["references"]:
            out.append(item)
        elif item.lower().endswith(".csv"):
            try:
                load_reference(item)
            except (ValueError, FileNotFoundError) as exc:
                raise ValueError(f"--references: {exc}") from None
            out.append(item)
        else:
            raise ValueError(f"--references: unknown reference {item!r}; allowed: "
                             f"{', '.join(names)} or a .csv file (columns t, Z_um, "
                             "theta_x_urad, theta_y_urad)")
    return out


def default_entries(selectors: Sequence[str], gains: Sequence[str], agents: Sequence[str], *,
                    explicit: bool, ilc_base: str = DEFAULT_ILC_BASE,
                    ilc_trials: int = ILC_TRIALS, quick: bool = False,
                    ilc_speeds: Sequence[float] | None = ILC_SPEEDS,
                    notes: list[str] | None = None) -> list[Entry]:
    """Build the entries of a run.

    Parameters
    ----------
    selectors : sequence of str
        From :func:`parse_entries` (baseline names, ``tuned``, ``agent``, ``ilc``).
    gains, agents : sequence of str
        ``--gains`` and ``--agent`` values; none given: ``"default"``.
    explicit : bool
        The selectors were asked for (``--entries``). Then a missing default
        (no shipped gains file, no ``rl`` extra, no ILC module) is an error,
        except ILC, which is skipped with a note; otherwise each is skipped
        with a note.
    ilc_base, ilc_trials, quick, ilc_speeds :
        See :func:`ilc_entry` (``quick``: the run is ``--quick``; ``ilc_speeds``:
        the speeds the ILC entry runs at, None: every speed of the run).
    notes : list, optional
        Receives one line per skipped entry.

    Returns
    -------
    list of Entry
        Baselines, tuned, agents, ILC, in that order.

    Raises
    ------
    ValueError
        ``--gains`` / ``--agent`` given while ``--entries`` excludes their kind,
        or an error of :func:`tuned_entries` / :func:`agent_entries`.
    """
    notes = [] if notes is None else notes
    if "ilc" in selectors:
        _check_ilc_args(ilc_base, ilc_trials)
    if gains and "tuned" not in selectors:
        raise ValueError("--gains given but --entries has no 'tuned'")
    if agents and "agent" not in selectors:
        raise ValueError("--agent given but --entries has no 'agent'")
    out = [baseline_entry(s) for s in selectors if s in BASELINES]
    if "tuned" in selectors:
        try:
            out += tuned_entries(list(gains) or ["default"], [e.name for e in out])
        except MissingDefaultError as exc:
            if explicit or gains:
                raise
            notes.append(f"tuned: skipped ({exc})")
    if "agent" in selectors:
        if agents or explicit:
            out += agent_entries(list(agents) or ["default"], [e.name for e in out])
        else:
            try:
                out += agent_entries(["default"], [e.name for e in out])
            except ValueError as exc:
                notes.append(f"agent: skipped ({exc})")
    if "ilc" in selectors:
        try:
            out.append(ilc_entry(ilc_base, ilc_trials, quick=quick, speeds=ilc_speeds))
        except MissingDefaultError as exc:
            notes.append(str(exc))
    if not out:
        raise ValueError("--entries: nothing to run" + (f" ({'; '.join(notes)})" if notes
                                                        else ""))
    return out


# --------------------------------------------------------------------------- the run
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
        Test plants (default :func:`~ztt_env.protocol.test_plants`), noise seed 0 each.
    calibration : str or Path, optional
        Calibration file (default the packaged one).
    notes : sequence of str
        Lines recorded in the output (e.g. skipped entries).
    ilc_process : bool
        Run the ILC entries in a second process, beside the other entries,
        when the machine has two cores or more (default True).
    """

    entries: Sequence[Entry]
    references: Sequence[str | Reference] = TEST_REFERENCES
    speeds: Sequence[float] = TEST_SPEEDS
    nominal_only: bool = False
    quick: bool = False
    noise_seeds: Sequence[int] | None = None
    plants: Sequence[StageParams] | None = None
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
class _Layout:
    """The runs of one reference: every plant set's noisy and noise-free runs."""

    plants: list[StageParams]
    seeds: list[int]
    sets: dict[str, tuple[slice, slice]]  # plant set -> (noisy runs, noise-free runs)
    plant_seeds: list[int] | None


def _noise_free(p: StageParams) -> StageParams:
    return p.replace(sensor_noise=False, quantization=False)


def _layout(cfg: ScoreboardConfig) -> _Layout:
    nominal = StageParams()
    seeds = list(cfg.noise_seeds) if cfg.noise_seeds is not None else (
        [TEST_NOISE_SEEDS[0]] if cfg.quick else list(TEST_NOISE_SEEDS))
    if not seeds:
        raise ValueError("no nominal noise seeds")
    plants: list[StageParams] = [nominal] * len(seeds) + [_noise_free(nominal)]
    run_seeds = [int(s) for s in seeds] + [0]
    sets = {"nominal": (slice(0, len(seeds)), slice(len(seeds), len(seeds) + 1))}
    plant_seeds: list[int] | None = None
    if not cfg.nominal_only:
        if cfg.plants is not None:
            tp = list(cfg.plants)
        else:
            plant_seeds = list(TEST_PLANT_SEEDS)[:QUICK_TEST_PLANTS if cfg.quick else None]
            tp = test_plants(seeds=plant_seeds)
        if tp:
            a = len(plants)
            plants += tp + [_noise_free(p) for p in tp]
            run_seeds += [TEST_PLANT_NOISE_SEED] * (2 * len(tp))
            sets["test"] = (slice(a, a + len(tp)), slice(a + len(tp), a + 2 * len(tp)))
    return _Layout(plants, run_seeds, sets, plant_seeds)


@dataclass(frozen=True)
class _Case:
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
    return _unique(name, taken)


def _cases(cfg: ScoreboardConfig, cal: dict[str, Any], dt: float) -> list[_Case]:
    """Build every (reference, speed) of the run, calibrated names at every speed."""
    out: list[_Case] = []
    taken: list[str] = []
    for spec in cfg.references:
        label = _label(spec, taken)
        taken.append(label)
        if isinstance(spec, Reference):
            out.append(_Case(label, 1.0, spec))
        elif str(spec) in cal["references"]:
            out += [_Case(label, float(k), calibrated_reference(
                str(spec), cal, speed=float(k), time_scale=cfg.time_scale(k), dt=dt))
                for k in cfg.speeds]
        else:
            try:
                out.append(_Case(label, 1.0, load_reference(spec, dt_out=dt)))
            except (ValueError, FileNotFoundError) as exc:
                raise ValueError(f"--references: {exc}") from None
    return out


def _agent_groups(cases: list[_Case], n_runs: int) -> list[list[int]]:
    """Group case indices for batched runners, longest first, up to :data:`AGENT_BATCH_BYTES`."""
    order = sorted(range(len(cases)), key=lambda i: -cases[i].reference.n_steps)
    groups: list[list[int]] = []
    for i in order:
        if groups:
            g = groups[-1]
            longest = cases[g[0]].reference.n_steps
            if (len(g) + 1) * n_runs * longest * 24 <= AGENT_BATCH_BYTES:
                g.append(i)
                continue
        groups.append([i])
    return groups


def _learning_plants(plants: Sequence[StageParams]) -> int:
    """Distinct plants an ILC entry learns on (the noise-free copies play those)."""
    return len({p for p in plants if p.sensor_noise or p.quantization}) or len(set(plants))


def _work(cfg: ScoreboardConfig, cases: list[_Case], n_runs: int,
          n_learn: int | None = None) -> list[tuple[str, Any, float]]:
    """Return the units of work in order, with rough seconds: ``(kind, key, seconds)``."""
    ctrl = [e for e in cfg.entries if e.runner is None]
    n_ctrl = len(ctrl) + (0 if any(e.is_paper_smc_ndo for e in ctrl) else 1)
    work: list[tuple[str, Any, float]] = []
    for i, c in enumerate(cases):
        work.append(("controllers", i, n_ctrl * n_runs * c.reference.n_steps
                     / _CONTROLLER_STEPS_PER_S))
    for e in cfg.entries:
        if e.runner is None:
            continue
        if e.batch_runs:
            compiled = getattr(e.runner, "compiled", False)
            for g in _agent_groups(cases, n_runs):
                steps = cases[g[0]].reference.n_steps
                replay = sum(cases[i].reference.n_steps for i in g) * n_runs
                policy = 0.0 if compiled else steps * _AGENT_STEP_S  # a policy call per step
                work.append((e.name, g, policy + replay / _CONTROLLER_STEPS_PER_S))
        else:  # ILC: identification, trials per learning plant, evaluation
            trials = e.trials or 1
            nl = n_runs if n_learn is None else n_learn
            ident = _ILC_QUICK_IDENT_RUNS if e.ilc_design == "quick" else _ILC_IDENT_RUNS
            for i, c in enumerate(cases):
                if not e.runs_at(c.speed):
                    continue
                ns = c.reference.n_steps
                runs = ident + nl * (trials + 1) + n_runs
                work.append((e.name, [i], _ILC_CASE_S + runs * ns * _ILC_STEP_S
                             + nl * trials * ns * _ILC_UPDATE_S))
    return work


def _prepare(cfg: ScoreboardConfig) -> tuple[dict[str, Any], list[_Case], _Layout]:
    cal = load_calibration(cfg.calibration)
    return cal, _cases(cfg, cal, float(StageParams().dt)), _layout(cfg)


def _parallel(cfg: ScoreboardConfig) -> bool:
    """Whether the ILC entries run in a second process (:func:`_start_remote`)."""
    return bool(cfg.ilc_process and (os.cpu_count() or 1) >= 2
                and any(e.kind == "ilc" for e in cfg.entries))


def _estimate(cfg: ScoreboardConfig, cases: list[_Case], lay: _Layout) -> float:
    load = _AGENT_LOAD_S if any(e.kind == "agent" for e in cfg.entries) else 0.0
    work = _work(cfg, cases, len(lay.plants), _learning_plants(lay.plants))
    ilc = {e.name for e in cfg.entries if e.kind == "ilc"}
    mine = sum(w[2] for w in work if w[0] in ilc)
    rest = load + sum(w[2] for w in work if w[0] not in ilc)
    return max(rest, mine + _SPAWN_S) if _parallel(cfg) else rest + mine


def estimate_seconds(cfg: ScoreboardConfig) -> float:
    """Return a rough wall time of ``cfg`` on one core [s] (a warm numba cache)."""
    _, cases, lay = _prepare(cfg)
    return _estimate(cfg, cases, lay)


def _duration_text(s: float) -> str:
    return "1 s or less" if s < 1.5 else f"{s:.0f} s" if s < 90 else f"{s / 60:.0f} min"


def _plan(cfg: ScoreboardConfig, cases: list[_Case], lay: _Layout, est: float) -> str:
    refs = list(dict.fromkeys(c.label for c in cases))
    n_nom = lay.sets["nominal"][0].stop
    sets = [f"nominal ({n_nom} noise seed{'s' if n_nom > 1 else ''})"]
    if "test" in lay.sets:
        a, _ = lay.sets["test"]
        sets.append(f"{a.stop - a.start} test plants")
    n_e = len(cfg.entries)
    return (f"scoreboard: {n_e} entr{'y' if n_e == 1 else 'ies'} "
            f"({', '.join(e.name for e in cfg.entries)}), {len(refs)} reference"
            f"{'' if len(refs) == 1 else 's'} ({', '.join(refs)}) at "
            f"{', '.join(f'x{k:g}' for k in cfg.speeds)}, on {' and '.join(sets)}, each run "
            f"also noise-free: {len(lay.plants)} runs per entry, reference and speed"
            + (" [quick: numbers not comparable]" if cfg.quick else "")
            + f"\nestimated time: about {_duration_text(est)} (rough: warm numba cache, "
            + ("ILC in a second process)" if _parallel(cfg) else "one core)"))


def plan_text(cfg: ScoreboardConfig) -> str:
    """Describe what ``cfg`` runs and how long it should take, in two lines."""
    _, cases, lay = _prepare(cfg)
    return _plan(cfg, cases, lay, _estimate(cfg, cases, lay))


def _axes(v: np.ndarray) -> dict[str, float | None]:
    return {a: _finite(float(x) * _UNIT) for a, x in zip(AXES, v, strict=True)}


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _finite_mean(x: np.ndarray) -> np.ndarray:
    """Mean over axis 0 of the finite entries (NaN where there is none)."""
    ok = np.isfinite(x)
    cnt = ok.sum(axis=0)
    tot = np.where(ok, x, 0.0).sum(axis=0)
    return np.divide(tot, cnt, out=np.full(tot.shape, np.nan), where=cnt > 0)


def _ilc_fields(m: RunMetrics, base: RunMetrics | None, base_name: str, noisy: slice,
                trials: int) -> dict[str, Any]:
    """Return the ``"ilc"`` record of an ILC cell: its base, the ratio to it, the trials."""
    out: dict[str, Any] = {"base": base_name, "ratio_to_base": None, "ratio_to_base_mean": None}
    if base is not None:
        r = cell_ratio(m.rmse_true[noisy], base.rmse_true[noisy])
        out["ratio_to_base"] = {a: _finite(float(x)) for a, x in zip(AXES, r, strict=True)}
        out["ratio_to_base_mean"] = _finite(float(np.mean(r)))
    if m.trial_rmse_measured is not None:
        t = m.trial_rmse_measured[noisy]
        mean = _finite_mean(t)
        out["trial_rmse_measured"] = {a: [_finite(float(v) * _UNIT) for v in mean[:, k]]
                                      for k, a in enumerate(AXES)}
        with np.errstate(divide="ignore", invalid="ignore"):
            steps = t[:, 1:] / t[:, :-1]
        steps = steps[np.isfinite(steps)]
        out["worst_step"] = float(steps.max()) if steps.size else None
    if m.trials_run is not None and m.kept_trial is not None:
        out["stopped"] = int(np.count_nonzero(m.trials_run[noisy] < trials))
        out["kept_trial_min"] = int(np.min(m.kept_trial[noisy]))
    return out


def _cell(entry: Entry, case: _Case, plant_set: str, runs: tuple[slice, slice], m: RunMetrics,
          denom: RunMetrics, base: RunMetrics | None = None,
          base_name: str = "") -> dict[str, Any]:
    noisy, nf = runs
    rt, rm = m.rmse_true[noisy], m.rmse_measured[noisy]
    d = denom.rmse_true[noisy]
    ratio = cell_ratio(rt, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        nf_mean = np.mean(m.rmse_true[nf], axis=0)
        floor = float(np.mean(nf_mean / np.mean(rt, axis=0)))
    ratio_mean = score(ratio)
    return {
        "entry": entry.name, "reference": case.label, "speed": case.speed,
        "plants": plant_set, "n_runs": int(rt.shape[0]),
        "duration_s": float(case.reference.duration),
        "rmse_true": _axes(np.mean(rt, axis=0)),
        "rmse_true_worst": _axes(np.max(rt, axis=0)) if plant_set == "test" else None,
        "rmse_measured": _axes(np.mean(rm, axis=0)),
        "rmse_true_noise_free": _axes(nf_mean),
        "ratio": {a: _finite(float(x)) for a, x in zip(AXES, ratio, strict=True)},
        "ratio_mean": _finite(ratio_mean),
        "noise_floor": bool(math.isfinite(floor) and floor < NOISE_FLOOR_RATIO),
        "saturated": int(m.saturation_count[noisy].sum()),
        "probe_out": int(m.probe_out_count[noisy].sum()),
        "diverged": int(np.count_nonzero(m.diverged[noisy])),
        "diverged_noise_free": int(np.count_nonzero(m.diverged[nf])),
    } | ({"ilc": _ilc_fields(m, base, base_name, noisy, int(entry.trials or 0))}
         if entry.kind == "ilc" else {})


def _scores(cells: list[dict[str, Any]], entries: Sequence[Entry],
            speeds: list[float]) -> list[dict[str, Any]]:
    out = []
    for e in entries:
        for k in speeds:
            for ps in PLANT_SETS:
                cs = [c for c in cells if c["entry"] == e.name and c["speed"] == k
                      and c["plants"] == ps]
                if not cs:
                    continue
                vals = [c["ratio"][a] for c in cs for a in AXES]
                value = None if any(v is None for v in vals) else score(vals)
                out.append({"entry": e.name, "speed": k, "plants": ps, "score": value,
                            "references": [c["reference"] for c in cs]})
    return out


def _run_entry(runner: Runner, references: list[Reference], plants: list[StageParams],
               seeds: list[int]) -> tuple[RunMetrics, float]:
    """Run every plant and seed of ``references`` through ``runner``; metrics and seconds."""
    t0 = time.perf_counter()
    n, k = len(plants), len(references)
    refs = [r for r in references for _ in range(n)]
    res = RunMetrics.of(runner(refs, plants * k, seeds * k), n * k)
    return res, time.perf_counter() - t0


def _start_remote(cfg: ScoreboardConfig, work: list[tuple[str, Any, float]],
                  cases: list[_Case], lay: _Layout
                  ) -> tuple[ProcessPoolExecutor | None, dict[tuple[str, tuple[int, ...]], Any]]:
    """Start the ILC entries' work in a second process, beside the rest (see ``ilc_process``).

    Returns the pool (None when nothing runs there) and a future per ``(entry, cases)``
    whose result is that of :func:`_run_entry`.
    """
    ilc = {e.name: e for e in cfg.entries if e.kind == "ilc"}
    mine = [(k, key) for k, key, _ in work if k in ilc]
    others = [k for k, _, _ in work if k not in ilc]
    if not (_parallel(cfg) and mine and others):
        return None, {}
    # spawn, not fork: the parent may hold threads (the progress bar) and numba's state
    pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
    futs = {(k, tuple(key)): pool.submit(_run_entry, ilc[k].runner,
                                         [cases[i].reference for i in key], lay.plants,
                                         lay.seeds) for k, key in mine}
    return pool, futs


def run_scoreboard(cfg: ScoreboardConfig, *, log: Callable[[str], None] = log_stderr,
                   progress: bool = True) -> dict[str, Any]:
    """Run every entry of ``cfg`` on the test protocol.

    A Ctrl-C stops the run; what finished is returned with ``"complete": false``.

    Parameters
    ----------
    cfg : ScoreboardConfig
    log : callable
        Receives the plan before the run and one line per note.
    progress : bool
        Show a tqdm bar on stderr.

    Returns
    -------
    dict
        The ``scoreboard.json`` content (RMSE in µm / µrad; see docs/scoreboard.md).
    """
    t_start = time.perf_counter()
    cal, cases, lay = _prepare(cfg)
    dt = float(StageParams().dt)
    n = len(lay.plants)
    est = _estimate(cfg, cases, lay)
    log(_plan(cfg, cases, lay, est))
    for note in cfg.notes:
        log(f"note: {note}")
    ctrl_entries = [e for e in cfg.entries if e.runner is None]
    denom_i = next((i for i, e in enumerate(ctrl_entries) if e.is_paper_smc_ndo), None)
    ctrls = [e.make_controller(dt) for e in ctrl_entries]
    if denom_i is None:  # the denominator runs even when its row is not asked for
        denom_i = len(ctrls)
        ctrls.append(make_controller("smc_ndo", dt=dt))
    # the base of each ILC entry runs in the same call (for its ratio to the base): the
    # entry with that gain set if there is one, else a row of its own that is not shown
    ilc_base: dict[str, tuple[int, str]] = {}
    for e in cfg.entries:
        if e.kind != "ilc":
            continue
        g = next((i for i, x in enumerate(ctrl_entries) if x.controller == e.controller
                  and (dict(x.gains) if x.gains else None) == (dict(e.gains) if e.gains
                                                                else None)), None)
        if g is None and e.controller == "smc_ndo" and not e.gains:
            g = denom_i
        if g is None:
            g = len(ctrls)
            ctrls.append(e.make_controller(dt))
        label = (ctrl_entries[g].name if g < len(ctrl_entries) else "smc_ndo" if g == denom_i
                 else f"{e.controller} ({(e.gains_file or 'given') if e.gains else 'paper'} "
                 "gains)")
        ilc_base[e.name] = (g, label)
    by_ctrl: dict[tuple[int, int], RunMetrics] = {}
    work = _work(cfg, cases, n, _learning_plants(lay.plants))
    # the bar counts estimated seconds of work (run sets differ in cost by 100x)
    bar = Progress(round(sum(w[2] for w in work)), unit="s of work",
                   enabled=progress and bool(work))
    done_s = 0.0
    denoms: dict[int, RunMetrics] = {}
    results: dict[tuple[str, int], RunMetrics] = {}
    timings: dict[str, float] = {"controllers_s": 0.0}
    by_speed: dict[str, dict[str, float]] = {}
    complete = True
    pool, remote = _start_remote(cfg, work, cases, lay)
    try:
        for kind, key, secs in work:
            t0 = time.perf_counter()
            if kind == "controllers":
                c = cases[key]
                ev = evaluate(ctrls, [c.reference], lay.plants, np.asarray(lay.seeds))
                for g, e in enumerate(ctrl_entries + [None] * (len(ctrls) - len(ctrl_entries))):
                    m = RunMetrics(ev.rmse_true[g, 0], ev.rmse_measured[g, 0],
                                   ev.saturation_count[g, 0], ev.probe_out_count[g, 0],
                                   ev.diverged[g, 0])
                    if g == denom_i:
                        denoms[key] = m
                    by_ctrl[(g, key)] = m
                    if e is not None:
                        results[(e.name, key)] = m
                timings["controllers_s"] += time.perf_counter() - t0
                what = f"{c.label} x{c.speed:g}"
            else:
                e = next(x for x in cfg.entries if x.name == kind)
                fut = remote.get((kind, tuple(key)))
                if fut is not None:  # ran in the second process: its own time
                    res, dt_s = fut.result()
                else:
                    res, dt_s = _run_entry(e.runner, [cases[i].reference for i in key],
                                           lay.plants, lay.seeds)
                for j, i in enumerate(key):
                    results[(e.name, i)] = res.take(slice(j * n, (j + 1) * n))
                timings[f"{e.name}_s"] = timings.get(f"{e.name}_s", 0.0) + dt_s
                if e.kind == "ilc":
                    sp = by_speed.setdefault(e.name, {})
                    for i in key:
                        k = f"{cases[i].speed:g}"
                        sp[k] = sp.get(k, 0.0) + dt_s / len(key)
                what = f"{e.name} " + ", ".join(f"{cases[i].label} x{cases[i].speed:g}"
                                                 for i in key)
            done_s += secs
            bar.update(round(done_s), what)
    except KeyboardInterrupt:
        complete = False
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(wait=complete, cancel_futures=True)
    if not complete:
        log("interrupted: writing the cells that finished")
    cells = []
    for e in cfg.entries:
        for i, c in enumerate(cases):
            m = results.get((e.name, i))
            if m is None or i not in denoms:
                continue
            g, label = ilc_base.get(e.name, (-1, ""))
            for ps, runs in lay.sets.items():
                cells.append(_cell(e, c, ps, runs, m, denoms[i], by_ctrl.get((g, i)), label))
    speeds = sorted({c.speed for c in cases})
    timings["total_s"] = time.perf_counter() - t_start
    timings["estimate_s"] = est
    tset = lay.sets.get("test")
    return {
        "format": "ztt-scoreboard/1", "version": __version__, "complete": complete,
        "protocol": {
            "references": list(dict.fromkeys(c.label for c in cases)),
            "speeds": [float(k) for k in cfg.speeds],
            "noise_seeds": lay.seeds[lay.sets["nominal"][0]],
            "test_plant_seeds": lay.plant_seeds if tset is not None else [],
            "n_test_plants": 0 if tset is None else tset[0].stop - tset[0].start,
            "test_plant_noise_seed": TEST_PLANT_NOISE_SEED,
            "calibration_id": cal.get("calibration_id"),
            "time_scale": cfg.time_scale(1.0), "quick": bool(cfg.quick),
            "comparable": not cfg.quick, "nominal_only": bool(cfg.nominal_only),
            "noise_floor_ratio": NOISE_FLOOR_RATIO,
            "ratio_to": "smc_ndo, paper gains, same plant and noise seed",
        },
        "units": dict(DISPLAY_UNITS),
        "entries": [e.to_dict() for e in cfg.entries],
        "cells": cells,
        "scores": _scores(cells, cfg.entries, speeds),
        "notes": list(cfg.notes),
        "timings": timings,
        "ilc_timings_by_speed": by_speed,
    }


# --------------------------------------------------------------------------- output
def _f(x: float | None, nd: int = 4) -> str:
    return "—" if x is None else f"{x:.{nd}g}"


def _r(x: float | None) -> str:
    """Format a ratio: three decimals below 10."""
    if x is None:
        return "—"
    return f"{x:.3f}" if x < 10 else f"{x:.1f}" if x < 100 else f"{x:.0f}"


def _speed_keys(data: dict[str, Any]) -> list[tuple[float, str]]:
    sp = sorted({c["speed"] for c in data["cells"]} | {s["speed"] for s in data["scores"]})
    return [(k, ps) for k in sp for ps in PLANT_SETS
            if any(s["speed"] == k and s["plants"] == ps for s in data["scores"])]


def _header(data: dict[str, Any]) -> list[str]:
    p = data["protocol"]
    nom = p["noise_seeds"]
    lines = []
    if p["quick"]:
        lines += ["**QUICK RUN: shortened references, fewer runs; the numbers are not "
                  "comparable with a full run.**", ""]
    if not data["complete"]:
        lines += ["**INCOMPLETE: interrupted; the cells below are those that finished.**", ""]
    lines.append(
        f"Calibration {p['calibration_id']}; references {', '.join(p['references'])} at "
        f"{', '.join(f'×{k:g}' for k in p['speeds'])}"
        + (f" (quick: time scale {p['time_scale']:g} at ×1, k times that at ×k, at most 1)"
           if p["time_scale"] != 1.0 else "")
        + f"; nominal: the nominal plant, mean over noise seed{'s' if len(nom) > 1 else ''} "
        + ", ".join(map(str, nom))
        + ("" if not p["n_test_plants"] else
           f"; test: {p['n_test_plants']} randomised test plants"
           + (f" (seeds {p['test_plant_seeds'][0]}–{p['test_plant_seeds'][-1]})"
              if p["test_plant_seeds"] else "")
           + f", noise seed {p['test_plant_noise_seed']}, mean and worst")
        + ". Ratio: true-pose RMSE over that of SMC-NDO with the paper's gains on the same "
        "run, mean over the runs (1.0 = the paper's SMC-NDO, lower is better). RMSE in µm (Z) "
        "and µrad (θx, θy). `*`: at the sensor-noise floor (noise-free true RMSE below "
        f"{p['noise_floor_ratio']:g} of the noisy one).")
    return lines


def summary_text(data: dict[str, Any]) -> str:
    """Return the scores and the mean-ratio matrix as Markdown (what ``ztt scoreboard`` prints).

    Rows of the matrix are reference × speed × plant set, columns the entries;
    each value is the mean over the axes of the cell's ratio.
    """
    names = [e["name"] for e in data["entries"]]
    keys = _speed_keys(data)
    lines = ["| entry | " + " | ".join(f"×{k:g} {ps}" for k, ps in keys) + " |",
             "|---|" + "---:|" * len(keys)]
    score = {(s["entry"], s["speed"], s["plants"]): s["score"] for s in data["scores"]}
    for nm in names:
        lines.append(f"| {nm} | " + " | ".join(_r(score.get((nm, k, ps))) for k, ps in keys)
                     + " |")
    out = ["Score (mean ratio over references and axes):", "", *lines, ""]
    cell = {(c["entry"], c["reference"], c["speed"], c["plants"]): c for c in data["cells"]}
    rows = list(dict.fromkeys((c["reference"], c["speed"], c["plants"]) for c in data["cells"]))
    rows.sort(key=lambda r: (data["protocol"]["references"].index(r[0])
                             if r[0] in data["protocol"]["references"] else 99, r[1],
                             PLANT_SETS.index(r[2])))
    out += ["Ratio per cell (mean over axes):", "",
            "| reference | speed | plants | " + " | ".join(names) + " |",
            "|---|---|---|" + "---:|" * len(names)]
    for r in rows:
        vals = []
        for nm in names:
            c = cell.get((nm, *r))
            if c is None:
                vals.append("")
            elif c["diverged"]:
                vals.append(f"div {c['diverged']}")
            else:
                vals.append(_r(c["ratio_mean"]) + ("*" if c["noise_floor"] else ""))
        out.append(f"| {r[0]} | ×{r[1]:g} | {r[2]} | " + " | ".join(vals) + " |")
    return "\n".join(out) + "\n"


def _ax3(d: dict[str, float | None] | None, fmt: Callable[[float | None], str] = _f) -> str:
    return "—" if d is None else ", ".join(fmt(d[a]) for a in AXES)


def scoreboard_markdown(data: dict[str, Any]) -> str:
    """Return ``scoreboard.md``: protocol, entries, scores, the ratio matrix and every cell."""
    lines = ["# Scoreboard: the test protocol (docs/model.md §7)", "", *_header(data), "",
             "## Entries", "", "| name | kind | controller | gains | from |",
             "|---|---|---|---|---|"]
    for e in data["entries"]:
        src = e.get("agent_dir") or e.get("gains_file") or ""
        if e["kind"] == "ilc":
            src = (f"{e['trials']} trials over {e['ilc_base']}"
                   + (f" (gains {e['gains_file']})" if e.get("gains_file") else "")
                   + (f", {e['design']} design" if e.get("design") == "quick" else ""))
        lines.append(f"| {e['name']} | {e['kind']} | {e['controller']} | "
                     f"{'paper' if e['gains'] is None else 'tuned'} | {src} |")
    if data["notes"]:
        lines += ["", *(f"- note: {n}" for n in data["notes"])]
    lines += ["", "## Summary", "",
              summary_text(data), "## Cells", "",
              "Per axis (Z, θx, θy): true-pose RMSE (mean; worst of the test plants), "
              "measured-pose RMSE, the noise-free true-pose RMSE, the ratio; samples saturated "
              "and out of probe range, diverged runs.", "",
              "| entry | reference | speed | plants | true | true worst | measured | "
              "noise-free true | ratio | sat. | probe out | div. |",
              "|---|---|---|---|---|---|---|---|---|---:|---:|---:|"]
    for c in data["cells"]:
        lines.append(f"| {c['entry']} | {c['reference']} | ×{c['speed']:g} | {c['plants']} | "
                     f"{_ax3(c['rmse_true'])} | {_ax3(c['rmse_true_worst'])} | "
                     f"{_ax3(c['rmse_measured'])} | {_ax3(c['rmse_true_noise_free'])} | "
                     f"{_ax3(c['ratio'], _r)} | {c['saturated']} | {c['probe_out']} | "
                     f"{c['diverged']} |")
    ilc = [c for c in data["cells"] if c.get("ilc")]
    if ilc:
        lines += ["", "## ILC", "",
                  "Per ILC cell: its base, the true-pose RMSE ratio to the base on the same "
                  "runs (Z, θx, θy; mean), the measured-pose RMSE of the first and last trial "
                  "(µm, µrad), the worst trial-to-trial step and the runs whose plant stopped "
                  "learning at the 1.05 guard.", "",
                  "| entry | reference | speed | plants | base | ratio to base | mean | "
                  "measured, trial 0 | measured, last trial | worst step | stopped |",
                  "|---|---|---|---|---|---|---:|---|---|---:|---:|"]
        for c in ilc:
            r = c["ilc"]
            tr = r.get("trial_rmse_measured")
            first = None if tr is None else {a: tr[a][0] for a in AXES}
            last = None if tr is None else {a: tr[a][-1] for a in AXES}
            lines.append(f"| {c['entry']} | {c['reference']} | ×{c['speed']:g} | "
                         f"{c['plants']} | {r['base']} | {_ax3(r['ratio_to_base'], _r)} | "
                         f"{_r(r['ratio_to_base_mean'])} | {_ax3(first)} | {_ax3(last)} | "
                         f"{_r(r.get('worst_step'))} | {r.get('stopped', '—')} |")
    lines += ["", timing_text(data), ""]
    return "\n".join(lines)


def timing_text(data: dict[str, Any]) -> str:
    """Return the wall time of a run and its parts in one line (ILC entries per speed)."""
    t = data["timings"]
    by_speed = data.get("ilc_timings_by_speed", {})
    parts = [f"controllers {t['controllers_s']:.1f} s"]
    for k, v in t.items():
        if k in ("total_s", "estimate_s", "controllers_s"):
            continue
        name = k[:-2]
        sp = by_speed.get(name)
        parts.append(f"{name} {v:.1f} s" + (" (" + ", ".join(
            f"×{x} {y:.1f} s" for x, y in sp.items()) + ")" if sp else ""))
    return (f"Wall time {t['total_s']:.1f} s (estimated {t['estimate_s']:.0f} s): "
            + "; ".join(parts) + ".")


def write_scoreboard(data: dict[str, Any], out_dir: str | Path,
                     figure: bool = True) -> list[Path]:
    """Write ``scoreboard.json``, ``scoreboard.md`` and (``figure``) the figures.

    The figures are ``scoreboard.png`` and, for an ILC entry, one
    ``ilc_<reference>.png`` per reference (:mod:`ztt.experiments.ilc_figure`).

    Parameters
    ----------
    data : dict
        From :func:`run_scoreboard`.
    out_dir : str or Path
        Created if missing.
    figure : bool

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "scoreboard.json", json.dumps(data, indent=2, allow_nan=False)
                      + "\n")
    write_text_atomic(out / "scoreboard.md", scoreboard_markdown(data))
    files = [out / "scoreboard.json", out / "scoreboard.md"]
    if figure:
        files.append(write_figure(data, out / "scoreboard.png"))
        files += write_ilc_figures(data, out)
    return files


def run_and_report(cfg: ScoreboardConfig, out_dir: str | Path, *, figure: bool = True,
                   progress: bool = True, log: Callable[[str], None] = log_stderr) -> bool:
    """Run ``cfg``, write its files under ``out_dir`` and print the summary table.

    Parameters
    ----------
    cfg : ScoreboardConfig
    out_dir : str or Path
    figure : bool
        Also draw ``scoreboard.png``.
    progress : bool
        Show the progress bar.
    log : callable
        Receives the plan and the notes (stderr by default).

    Returns
    -------
    bool
        The run completed (False: interrupted; the finished cells are written).
    """
    data = run_scoreboard(cfg, log=log, progress=progress)
    files = write_scoreboard(data, out_dir, figure=figure)
    print(("QUICK RUN (numbers not comparable)\n\n" if cfg.quick else "")
          + ("INCOMPLETE (interrupted)\n\n" if not data["complete"] else "")
          + summary_text(data))
    print(timing_text(data))
    print(f"wrote {', '.join(p.name for p in files)} under {out_dir}/ "
          f"({data['timings']['total_s']:.1f} s)")
    return bool(data["complete"])
