"""Planning in a twin: a feed-forward for a reference, learned by ILC before the stage runs it.

A twin of the stage (``ztt identify``'s ``twin.json``) stands in for the stage during the
repetitions that iterative learning control needs (:mod:`baselines.ilc`): every trial
runs in the twin, with its sensor noise and ADC off (:func:`planning_plant`), so no trial
of the reference ever runs on the stage. The plan keeps the trial whose true-pose error
in the twin is lowest (the twin knows its true pose; trial 0 is the base alone, so a plan
never predicts worse than its base), and the stage then runs the base on the reference
shifted by the planned offset, with the planned effort added at the amplifier input.

The learning's design is :data:`PLAN_DESIGN`: the ILC's default (chosen on validation
curves, docs/ilc.md) with the fewest identification repeats it allows, since the repeats
measure a noise that the twin does not have.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.ilc import (
    ILCDesign,
    LearningFilter,
    identify_closed_loop,
    learning_filter,
    offset_reference,
)
from baselines.ilc.runs import rmse_of, split_paths
from ztt_env.files import write_text_atomic
from ztt_env.loop import ClosedLoopResult, Controller, simulate
from ztt_env.metrics import DISPLAY_SCALE, tracking_metrics
from ztt_env.params import StageParams
from ztt_env.references import Reference

__all__ = ["PLAN_DESIGN", "Plan", "plan_feedforward", "planning_plant", "run_planned",
           "write_feedforward", "read_feedforward", "FF_COLUMNS"]

#: The design of a plan's learning (see the module docstring).
PLAN_DESIGN = ILCDesign(identification_repeats=2)
_OFF = ("Z_um", "theta_x_urad", "theta_y_urad")
_EFF = ("effort_Z", "effort_theta_x", "effort_theta_y")
_REF = tuple(f"ref_{c}" for c in _OFF)
#: Columns of ``feedforward.csv``: time, the reference offset [µm, µrad], the effort
#: [effort units] and the reference the plan is for [µm, µrad].
FF_COLUMNS: tuple[str, ...] = ("t", *_OFF, *_EFF, *_REF)


def planning_plant(twin: StageParams) -> StageParams:
    """Return the twin a plan learns in: its sensor noise and ADC off."""
    return twin.replace(sensor_noise=False, quantization=False)


@dataclass(frozen=True)
class Plan:
    """A planned feed-forward and how it was learned.

    Attributes
    ----------
    reference : Reference
    offset, effort : numpy.ndarray, shape (n_steps, 3)
        Reference offset [m, rad] and effort [effort units] (zeros where the design has
        no such path).
    rmse_true : numpy.ndarray, shape (trials + 1, 3)
        The twin's true-pose RMSE of each trial [m, rad]; row 0 is the base alone.
    chosen : int
        The trial kept (lowest mean over axes of the RMSE relative to trial 0).
    design : ILCDesign
    filter : LearningFilter
        The learning filter (its ``bound`` is the convergence bound).
    """

    reference: Reference
    offset: np.ndarray
    effort: np.ndarray
    rmse_true: np.ndarray
    chosen: int
    design: ILCDesign
    filter: LearningFilter


def _split(x: np.ndarray, design: ILCDesign) -> tuple[np.ndarray, np.ndarray]:
    """Return :func:`baselines.ilc.runs.split_paths` of ``x``, zeros for a path not learned."""
    off, eff = split_paths(x, design.paths)
    zero = np.zeros((x.shape[0], 3))
    return (zero if off is None else off), (zero if eff is None else eff)


def run_planned(reference: Reference, controller: Controller, params: StageParams,
                offset: np.ndarray | None, effort: np.ndarray | None,
                seed: int = 0) -> ClosedLoopResult:
    """Run the base on ``reference + offset`` with ``effort`` added at the plant input.

    The result's reference and metrics are ``reference``'s: the error is the pose's from the
    reference the user wants, not from the shifted one the base tracks. A zero (or absent)
    feed-forward runs exactly :func:`ztt_env.loop.simulate` of the base.
    """
    if offset is None:
        return simulate(reference, controller, params, seed=seed, residual=effort)
    res = simulate(offset_reference(reference, offset), controller, params, seed=seed,
                   residual=effort)
    m = tracking_metrics(reference.pos, res.q_meas, res.q_true, res.effort, res.flags,
                         reference.metric_start)
    return dataclasses.replace(res, reference=reference, metrics=m)


def plan_feedforward(reference: Reference, controller: Controller, twin: StageParams,
                     design: ILCDesign | None = None) -> Plan:
    """Learn a feed-forward for ``reference`` over ``controller`` in ``twin``.

    Parameters
    ----------
    reference : Reference
    controller : Controller
        The base that will run it on the stage.
    twin : StageParams
        The stage's twin; the learning runs in :func:`planning_plant` of it.
    design : ILCDesign, optional
        Default :data:`PLAN_DESIGN`.

    Returns
    -------
    Plan
    """
    design = PLAN_DESIGN if design is None else design
    plant = planning_plant(twin)
    model = identify_closed_loop(reference, controller, plant, design=design)
    filt = learning_filter(model, design)
    ms = reference.metric_start
    x = np.zeros((reference.n_steps, design.n_inputs))
    rmse = np.full((design.trials + 1, 3), np.nan)
    best, best_x, best_score = 0, x, np.inf
    for j in range(design.trials + 1):
        off, eff = _split(x, design)
        res = run_planned(reference, controller, plant, off, eff)
        if res.diverged:
            break
        e = reference.pos - res.q_meas  # the twin's measured pose is its true pose
        rmse[j] = rmse_of(reference.pos - res.q_true, ms)
        score = float(np.mean(rmse[j] / rmse[0]))
        if score < best_score:
            best, best_x, best_score = j, x, score
        if j < design.trials:
            x = filt.update(x, e)
    off, eff = _split(best_x, design)
    return Plan(reference=reference, offset=off, effort=eff, rmse_true=rmse, chosen=best,
                design=design, filter=filt)


def write_feedforward(path: str | Path, plan: Plan) -> Path:
    """Write ``feedforward.csv`` (:data:`FF_COLUMNS`, one row per sample); atomic."""
    r = plan.reference
    t = np.arange(r.n_steps) * r.dt
    cols = [t, *(plan.offset.T * DISPLAY_SCALE), *plan.effort.T, *(r.pos.T * DISPLAY_SCALE)]
    row = ",".join(["%.7f"] + ["%.15g"] * 9)
    body = "\n".join(row % v for v in zip(*(c.tolist() for c in cols), strict=True))
    return write_text_atomic(path, ",".join(FF_COLUMNS) + "\n" + body + "\n")


def read_feedforward(path: str | Path, reference: Reference) -> tuple[np.ndarray, np.ndarray]:
    """Read ``feedforward.csv`` for ``reference``; return ``(offset, effort)`` in SI.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        One line naming the file: other columns, another length or sample rate than the
        reference's, or a plan for another reference (its ``ref_*`` columns differ).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"feed-forward file {str(p)!r} does not exist")
    lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
    head = [c.strip() for c in lines[0].split(",")] if lines else []
    if tuple(head) != FF_COLUMNS:
        raise ValueError(f"{p}: columns {', '.join(head) or '(none)'}; a feed-forward of "
                         f"`ztt plan` has {', '.join(FF_COLUMNS)}")
    try:
        data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{p}: not a CSV of numbers ({exc})") from None
    if data.shape[0] != reference.n_steps:
        raise ValueError(f"{p}: {data.shape[0]} rows, but the reference {reference.name!r} "
                         f"has {reference.n_steps} samples; plan this reference with `ztt "
                         "plan`")
    steps = np.diff(data[:, 0])
    if data.shape[0] > 1 and not np.allclose(steps, reference.dt, rtol=0, atol=2e-7):
        raise ValueError(f"{p}: a sample step of {steps[0]:.7g} s; the reference runs at "
                         f"{reference.dt:g} s")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{p}: a value is not finite")
    ref = data[:, 7:10] / DISPLAY_SCALE
    tol = 1e-8 * np.abs(reference.pos).max(axis=0) + 1e-14
    bad = np.abs(ref - reference.pos) > tol
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise ValueError(f"{p}: planned for another reference than {reference.name!r} "
                         f"(row {row + 2} differs); plan this reference with `ztt plan`")
    return data[:, 1:4] / DISPLAY_SCALE, np.ascontiguousarray(data[:, 4:7])
