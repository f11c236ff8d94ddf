"""``ztt simulate`` and ``ztt plan``: runs on a plant, open or closed loop, with a plan.

``simulate`` is the virtual stage: it plays a design's voltages open loop, or runs a
closed loop (optionally with a ``ztt plan`` feed-forward), on any ``--plant`` file and writes
what the probes measure; ``plan`` learns a feed-forward for a reference by ILC in a twin
(:mod:`baselines.plan`). The parsers are in :mod:`ztt.twin_commands`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from baselines import make_controller
from baselines.gains_file import read_gains_file
from baselines.plan import (
    PLAN_DESIGN,
    plan_feedforward,
    read_feedforward,
    run_planned,
    write_feedforward,
)
from ztt.args import UsageError, in_flag
from ztt.experiments.twin_report import plan_figure
from ztt.twin_commands import SIM_CONTROLLERS, check_out_file, plant_arg
from ztt_env import StageParams
from ztt_env.calibration import calibrated_reference, load_calibration
from ztt_env.console import log_stderr
from ztt_env.files import write_json_atomic
from ztt_env.plant import FLAG_PROBE, FLAG_SAT, simulate_open_loop
from ztt_env.references import Reference, load_reference
from ztt_env.twin.records import Record, effort_to_volts, read_record, volts_to_effort, write_record

__all__ = ["cmd_simulate", "cmd_plan", "closed_loop_reference"]


def closed_loop_reference(text: str, speed: float, params: StageParams) -> Reference:
    """Return ``--reference``: a calibrated test name at ``speed``, another name or a CSV."""
    cal = load_calibration(None)
    if text in cal["references"]:
        return calibrated_reference(text, speed=speed, dt=params.dt)
    if speed != 1.0:
        raise UsageError(f"--speed: only a calibrated reference ({', '.join(cal['references'])}"
                         f") runs at a speed; {text!r} runs at its own timing")
    return load_reference(text, **({"dt_out": params.dt} if text.lower().endswith(".csv")
                                   else {}))


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run ``ztt simulate``."""
    out = check_out_file(args.out, "--out")
    closed = args.reference is not None
    if closed == (args.voltages is not None):
        raise UsageError("simulate: give --voltages FILE.csv (open loop) or --reference REF "
                         "--controller NAME (closed loop)")
    if not closed:
        for flag, v in (("--controller", args.controller), ("--gains", args.gains),
                        ("--feedforward", args.feedforward), ("--speed", args.speed)):
            if v is not None:
                raise UsageError(f"{flag}: only a closed-loop run (--reference) takes it")
    params = plant_arg(args.plant)
    t0 = time.perf_counter()
    if closed:
        rec, summary = _closed_loop(args, params)
    else:
        with in_flag("--voltages"):
            design = read_record(args.voltages, need=("volts",), allow=("volts",),
                                 params=params)
        res = simulate_open_loop(volts_to_effort(design.volts, params), params, seed=args.seed)
        flags = res.flags[0]
        rec = Record(t=design.t, volts=design.volts, pose=res.q_meas[0],
                     true_pose=res.q_true[0] if args.true_pose else None)
        summary = {"kind": "open_loop", "voltages": str(args.voltages)}
        summary.update(_counts(flags, diverged=False))
    summary.update(plant=str(args.plant) if args.plant else "paper", seed=args.seed,
                   n_samples=len(rec.t), columns=rec.columns())
    out.parent.mkdir(parents=True, exist_ok=True)
    write_record(out, rec)
    side = out.with_suffix(".json")
    write_json_atomic(side, summary)
    print(f"wrote {out} and {side} ({len(rec.t)} samples, {time.perf_counter() - t0:.1f} s)")
    if summary["saturation_count"] or summary["probe_out_count"] or summary["diverged"]:
        log_stderr(f"ztt: warning: {summary['saturation_count']} saturated samples, "
                   f"{summary['probe_out_count']} with a probe out of range, diverged: "
                   f"{summary['diverged']}")
    return 0


def _counts(flags: np.ndarray, diverged: bool) -> dict[str, Any]:
    return {"saturation_count": int(np.count_nonzero(flags & FLAG_SAT)),
            "probe_out_count": int(np.count_nonzero(flags & FLAG_PROBE)),
            "diverged": bool(diverged)}


def _controller(args: argparse.Namespace, params: StageParams) -> Any:
    """Return ``--controller`` with ``--gains`` (one-line errors naming the flags)."""
    if args.controller is None:
        raise UsageError(f"--controller: a closed-loop run needs one; allowed: "
                         f"{', '.join(SIM_CONTROLLERS)}")
    if args.controller not in SIM_CONTROLLERS:
        raise UsageError(f"--controller: {args.controller!r} is not allowed; allowed: "
                         f"{', '.join(SIM_CONTROLLERS)}")
    gains = None
    if args.gains is not None:
        with in_flag("--gains"):
            _, gains = read_gains_file(args.gains, args.controller)
    return make_controller(args.controller, gains=gains, dt=params.dt)


def _check_plan_base(path: Path, args: argparse.Namespace) -> None:
    """Refuse a plan learned over another base: its ``plan.json`` (beside it) names the base."""
    side = path.with_name("plan.json")
    if not side.is_file():
        return  # a feed-forward moved without its plan.json: the reference check alone
    doc = json.loads(side.read_text())
    want = (doc.get("controller"), doc.get("gains"))
    have = (args.controller, args.gains or "paper")
    if want != have:
        raise ValueError(f"{path} was planned over {want[0]} with gains {want[1]} "
                         f"({side}); this run is {have[0]} with gains {have[1]}: plan it "
                         "over this base, or run that base")


def _closed_loop(args: argparse.Namespace, params: StageParams) -> tuple[Record, dict]:
    ctrl = _controller(args, params)
    args.speed = 1.0 if args.speed is None else args.speed
    with in_flag("--reference"):
        ref = closed_loop_reference(args.reference, args.speed, params)
    offset = effort = None
    if args.feedforward is not None:
        with in_flag("--feedforward"):
            offset, effort = read_feedforward(args.feedforward, ref)
            _check_plan_base(Path(args.feedforward), args)
    run = run_planned(ref, ctrl, params, offset, effort, seed=args.seed)
    rec = Record(t=run.t, volts=effort_to_volts(run.effort, params), pose=run.q_meas,
                 ref=ref.pos, true_pose=run.q_true if args.true_pose else None)
    summary = {"kind": "closed_loop", "reference": args.reference, "speed": args.speed,
               "controller": args.controller, "gains": args.gains or "paper",
               "feedforward": args.feedforward,
               "metrics": run.metrics.to_dict()}
    summary.update(_counts(run.flags, run.diverged))
    return rec, summary


def cmd_plan(args: argparse.Namespace) -> int:
    """Run ``ztt plan``."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {args.out!r} exists and is not a directory")
    twin = plant_arg(args.plant)
    ctrl = _controller(args, twin)
    with in_flag("--reference"):
        ref = closed_loop_reference(args.reference, args.speed, twin)
    log_stderr(f"plan: {PLAN_DESIGN.trials} ILC trials of {ref.name} ({ref.n_steps} samples) "
               f"over {args.controller} in the noise-free twin {args.plant or '(the paper stage)'}"
               ", after its closed-loop identification")
    t0 = time.perf_counter()
    plan = plan_feedforward(ref, ctrl, twin)
    seconds = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    write_feedforward(out / "feedforward.csv", plan)
    rmse = plan.rmse_true * 1e6
    doc = {"reference": args.reference, "speed": args.speed, "plant": args.plant,
           "controller": args.controller, "gains": args.gains or "paper",
           "predicted_rmse_true": [dict(zip(("Z", "theta_x", "theta_y"), map(float, r),
                                            strict=True)) for r in rmse],
           "units": {"Z": "um", "theta_x": "urad", "theta_y": "urad"},
           "chosen_trial": plan.chosen, "convergence_bound": float(plan.filter.bound),
           "convergence_bound_crossval": float(plan.filter.bound_crossval),
           "design": plan.design.to_dict(), "seconds": round(seconds, 3),
           "apply": "the base tracks reference + offset (columns Z_um, theta_x_urad, "
                    "theta_y_urad); effort_* adds at the amplifier input through the "
                    "nominal allocation"}
    write_json_atomic(out / "plan.json", doc)
    if not args.no_figures:
        plan_figure(rmse, plan.chosen, ref.name, out / "plan.png")
    ratio = rmse[plan.chosen] / rmse[0]
    print(f"plan: trial {plan.chosen} of {PLAN_DESIGN.trials} kept; the twin predicts "
          f"{', '.join(f'{x:.3f}' for x in ratio)} of the base's true-pose RMSE "
          f"(Z, θx, θy); bound {plan.filter.bound:.3f}; {seconds:.1f} s")
    print(f"wrote feedforward.csv, plan.json under {out}/; run it with `ztt simulate ... "
          f"--reference {args.reference} --feedforward {out / 'feedforward.csv'}`")
    return 0
