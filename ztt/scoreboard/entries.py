"""Scoreboard entries: the rows of a run, their metrics, and the gain sets' entries.

An :class:`Entry` is a row: a baseline with the paper's gains, tuned gains, a
residual agent or a policy (:mod:`ztt.scoreboard.agent_entries`), or ILC over
a base controller (:mod:`ztt.scoreboard.ilc_entry`). An entry that is not a
gain set runs through a :class:`Runner`, which returns :class:`RunMetrics`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from baselines import CONTROLLERS, Controller, make_controller
from baselines.gains_file import DEFAULT_GAINS, default_gains_path
from baselines.gains_file import read_gains as read_gains_any
from ztt_env import StageParams
from ztt_env.loop.registry import controller_names, registered_factory
from ztt_env.references import Reference

#: The paper's baselines, by ztt controller name.
BASELINES: tuple[str, ...] = tuple(n for n in CONTROLLERS if n != "none")
#: Entry kinds.
KINDS: tuple[str, ...] = ("baseline", "tuned", "agent", "ilc", "twin")
#: What ``--entries`` selects: a baseline by name, or every entry of a kind.
SELECTORS: tuple[str, ...] = BASELINES + ("tuned", "agent", "ilc", "twin")
#: What runs without ``--entries``: every kind but ``twin``, whose first run fits a twin
#: of every plant (``--entries ...,twin`` adds it).
DEFAULT_SELECTORS: tuple[str, ...] = BASELINES + ("tuned", "agent", "ilc")


def own_controllers() -> tuple[str, ...]:
    """Return the registered controllers of your own (:mod:`ztt_env.loop.registry`).

    An entry may run one by name with its default gains (``--entries pi_notch``),
    beside :data:`BASELINES`.
    """
    return tuple(n for n in controller_names()
                 if n not in CONTROLLERS and not _of_the_project(n))


def _of_the_project(name: str) -> bool:
    """Return whether the registered controller ``name`` is the project's, not your own.

    The project registers named gain sets of the paper's laws (``tuned_smc_ndo``). A
    controller whose package fails to import counts as your own (it fails when run).
    """
    try:
        module = getattr(registered_factory(name), "__module__", "") or ""
    except Exception:  # noqa: BLE001 - a broken entry point of another package
        return False
    return module.split(".")[0] in ("ztt_env", "baselines", "tuning", "agents", "ztt")


class MissingDefaultError(ValueError):
    """A ``default`` file (shipped gains, shipped agent, ILC module) is not available."""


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


def runs_by_reference(references: Sequence[Reference]) -> list[list[int]]:
    """Return the indices of the runs of each reference object, in first-seen order.

    A runner that learns per reference (ILC, a plan) learns once for each group.
    """
    groups: dict[int, list[int]] = {}
    for i, r in enumerate(references):
        groups.setdefault(id(r), []).append(i)
    return list(groups.values())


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
    agent : str, optional
        An agent entry of ``--agent``: the agent's own label (e.g.
        ``smc_ndo+linear``; the entry is named after its directory).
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
    agent: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"entry kind {self.kind!r}; allowed: {list(KINDS)}")
        if self.controller not in BASELINES and self.controller not in own_controllers():
            raise ValueError(f"entry {self.name!r}: controller {self.controller!r}; allowed: "
                             f"{[*BASELINES, *own_controllers()]}")
        if self.kind in ("agent", "ilc", "twin") and self.runner is None:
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
            if self.agent is not None:
                d["agent"] = self.agent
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
    """Return the baseline entry ``name`` (``pid``, ``smc``, ``smc_ndo``: the paper's gains).

    A registered controller of your own (:func:`own_controllers`) runs with
    its default gains.
    """
    if name not in BASELINES and name not in own_controllers():
        raise ValueError(f"unknown baseline {name!r}; allowed: "
                         f"{[*BASELINES, *own_controllers()]}")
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
                e = Entry(name=unique_name(f"tuned-{ctrl}", names), kind="tuned", controller=ctrl,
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


def unique_name(name: str, taken: Sequence[str]) -> str:
    """Return ``name``, or ``name#2``, ``name#3``, ... if it is in ``taken``."""
    label, k = name, 2
    while label in taken:
        label, k = f"{name}#{k}", k + 1
    return label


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
            e = Entry(name=unique_name(f"tuned-{a.controller}", names), kind="tuned",
                      controller=a.controller, gains=dict(a.gains), gains_file=a.gains_file)
        if any(x.controller == e.controller and x.gains == e.gains and x.runner is None
               for x in out) or e.name in names:
            continue
        names.append(e.name)
        out.append(e)
    return out

