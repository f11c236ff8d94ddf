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
measure a noise that the twin does not have. It keeps the paired excitation runs and
the ten trials: on validation curves one run per channel and eight trials score within
1 % (``python benchmarks/plan_design.py``), but on the logo at ×50 they leave the twin
entry at 0.35 of the tuned base instead of 0.12 (docs/protocol-record.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.ilc import (
    PATHS,
    ILCDesign,
    LearningFilter,
    identify_closed_loops,
    learning_filter,
    offset_reference,
)
from baselines.ilc.runs import Runs, rows_of, run_batch, split_paths
from ztt_env.files import write_text_atomic
from ztt_env.loop import ClosedLoopResult, Controller, simulate
from ztt_env.metrics import DISPLAY_SCALE, tracking_metrics
from ztt_env.params import StageParams
from ztt_env.references import Reference

__all__ = ["PLAN_DESIGN", "Plan", "plan_feedforward", "plan_feedforwards", "planning_plant",
           "run_planned", "run_planned_batch", "write_feedforward", "read_feedforward",
           "FF_COLUMNS"]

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


def run_planned_batch(reference: Reference, controller: Controller,
                      plants: Sequence[StageParams], seeds: Sequence[int],
                      plans: Sequence[Plan]) -> Runs:
    """Run :func:`run_planned` of ``plans[i]`` on ``plants[i]`` with ``seeds[i]``, in one batch.

    The compiled batch of :func:`baselines.ilc.runs.run_batch`; runs that share a plan
    object share its inputs. The metrics are against ``reference`` itself.
    """
    uniq = list({id(p): p for p in plans}.values())
    bad = [p for p in uniq if p.offset.shape != (reference.n_steps, 3)
           or p.effort.shape != (reference.n_steps, 3)]
    if bad:
        raise ValueError(f"a plan has {bad[0].offset.shape[0]} samples; the reference "
                         f"{reference.name!r} has {reference.n_steps}")
    pos = {id(p): k for k, p in enumerate(uniq)}
    x = np.stack([np.concatenate([p.offset, p.effort], axis=1) for p in uniq])
    rows = np.array([pos[id(p)] for p in plans], dtype=np.int64)
    return run_batch(reference, controller, list(plants), np.asarray(seeds, dtype=np.int64),
                     rows_of(x, rows), PATHS)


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
    return plan_feedforwards(reference, controller, [twin], design)[0]


#: Values per sample and twin that a group of :func:`plan_feedforwards` keeps: the trial's
#: error (3), the inputs and the best inputs so far (6 each).
_VALUES_PER_SAMPLE = 15
#: Values a group keeps (about 270 MB): twins learn in groups that fit.
_BATCH_VALUES = 1 << 25


def plan_feedforwards(reference: Reference, controller: Controller,
                      twins: Sequence[StageParams], design: ILCDesign | None = None
                      ) -> list[Plan]:
    """Run :func:`plan_feedforward` in each of ``twins``, every trial in one compiled batch.

    Each twin learns with its own identified model and filter, as alone; the twins'
    identification runs and trials run together (:func:`baselines.ilc.identify_closed_loops`
    and one batch per trial), in groups whose arrays fit in about 270 MB; each twin's plan
    is the one it learns alone, to round-off.

    Returns
    -------
    list of Plan
        One per twin, in order.
    """
    design = PLAN_DESIGN if design is None else design
    plants = [planning_plant(t) for t in twins]
    group = max(1, _BATCH_VALUES // (_VALUES_PER_SAMPLE * reference.n_steps))
    out: list[Plan] = []
    for g in range(0, len(plants), group):
        out += _plan_group(reference, controller, plants[g:g + group], design)
    return out


def _plan_group(reference: Reference, controller: Controller, plants: list[StageParams],
                design: ILCDesign) -> list[Plan]:
    """Learn a plan in each of ``plants`` (noise-free twins), the trials in one batch each."""
    models = identify_closed_loops(reference, controller, plants, design=design)
    filts = [learning_filter(m, design) for m in models]
    n_p, nt = len(plants), design.trials + 1
    x = np.zeros((n_p, reference.n_steps, design.n_inputs))
    best_x = x.copy()
    rmse = np.full((n_p, nt, 3), np.nan)
    best, best_score = np.zeros(n_p, dtype=np.int64), np.full(n_p, np.inf)
    active = np.arange(n_p)
    for j in range(nt):
        # the twin's measured pose is its true pose (no sensor noise, no ADC)
        res = run_batch(reference, controller, [plants[k] for k in active],
                        np.zeros(len(active), dtype=np.int64), rows_of(x, active),
                        design.paths, errors=j < nt - 1)
        going = []
        for a, k in enumerate(active):
            if res.diverged[a]:
                continue
            rmse[k, j] = res.rmse_true[a]
            score = float(np.mean(rmse[k, j] / rmse[k, 0]))
            if score < best_score[k]:
                best[k], best_score[k], best_x[k] = j, score, x[k]
            if j < nt - 1 and res.error is not None:
                x[k] = filts[k].update(x[k], res.error[a])
                going.append(k)
        del res
        active = np.asarray(going, dtype=np.int64)
        if not len(active):
            break
    plans = []
    for k in range(n_p):
        off, eff = _split(best_x[k], design)
        plans.append(Plan(reference=reference, offset=off, effort=eff, rmse_true=rmse[k],
                          chosen=int(best[k]), design=design, filter=filts[k]))
    return plans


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
