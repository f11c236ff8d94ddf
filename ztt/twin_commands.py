"""``ztt identify``, ``ztt simulate`` and ``ztt plan``: a twin of a stage from the command line.

::

    ztt identify --design FILE.csv [--duration S] [--amplitude V] [--seed N]
    ztt simulate --plant PLANT.json --voltages FILE.csv --out RUN.csv [--seed N]
    ztt identify RUN.csv --out DIR
    ztt simulate --plant DIR/twin.json --reference REF --controller NAME --out RUN.csv
    ztt plan --plant DIR/twin.json --reference REF --controller NAME --out PLAN

The design is what a user plays on their stage; ``simulate`` is a virtual stage that
plays it (or runs a closed loop) on any ``--plant`` file; ``identify`` fits a twin to what
the probes measured; ``plan`` learns a feed-forward for a reference in the twin
(docs/twin.md).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ztt.args import UsageError, float_arg, in_flag, int_arg
from ztt.experiments.bench import load_plant_file
from ztt.experiments.twin_report import write_report
from ztt_env import StageParams
from ztt_env.calibration import SPEED_RANGE
from ztt_env.console import log_stderr
from ztt_env.files import write_json_atomic
from ztt_env.protocol import MAX_SEED
from ztt_env.twin.design import (
    AMPLITUDE_RANGE_V,
    DEFAULT_AMPLITUDE_V,
    DEFAULT_DURATION_S,
    DURATION_RANGE_S,
    design_experiment,
    segments,
)
from ztt_env.twin.identify import identify
from ztt_env.twin.records import (
    Record,
    read_record,
    write_record,
)

__all__ = ["add_parsers", "plant_arg", "check_out_file", "SIM_CONTROLLERS"]

#: The controllers ``ztt simulate --controller`` takes.
SIM_CONTROLLERS = ("pid", "smc", "smc_ndo")


def plant_arg(path: str | None) -> StageParams:
    """Read a ``--plant`` file (the paper's stage for None), errors naming the flag."""
    if path is None:
        return StageParams()
    with in_flag("--plant"):
        return load_plant_file(path)


def check_out_file(path: str, flag: str, suffix: str = ".csv") -> Path:
    """Return ``flag``'s output file, refused in one line unless a ``suffix`` file can go there."""
    p = Path(path)
    if p.suffix.lower() != suffix:
        raise UsageError(f"{flag}: {path!r} must end in {suffix}")
    if p.is_dir():
        raise UsageError(f"{flag}: {path!r} is a directory; give a file name ending in {suffix}")
    if p.parent.exists() and not p.parent.is_dir():
        raise UsageError(f"{flag}: {str(p.parent)!r} is not a directory")
    return p


def _cmd_design(args: argparse.Namespace) -> int:
    out = check_out_file(args.design, "--design")
    params = plant_arg(args.plant)
    with in_flag("--amplitude"):
        exp = design_experiment(args.duration, args.amplitude, args.seed, params)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_record(out, Record(t=exp.t, volts=exp.volts))
    print(f"wrote {out}: {len(exp.t)} samples at {1 / exp.dt:g} Hz ({exp.t[-1] + exp.dt:g} s "
          f"of stage time), amplitude {exp.amplitude:g} V about the bias {params.v_bias:g} V")
    for name, (a, b) in exp.bounds.items():
        print(f"  {name:10s} {a * exp.dt:7.2f} – {b * exp.dt:7.2f} s")
    print("play it open loop on the stage at its sample rate and record the probes' pose "
          "(columns t, v1, v2, v3, Z_um, theta_x_urad, theta_y_urad); then "
          "`ztt identify RUN.csv --out DIR` (docs/twin.md)")
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
    if args.design is not None:
        if args.run is not None:
            raise UsageError(f"--design: give either --design FILE.csv (write an experiment) "
                             f"or a run to fit ({args.run!r}), not both")
        for flag, v in (("--out", args.out), ("--no-figures", args.no_figures or None)):
            if v is not None:
                raise UsageError(f"{flag}: only a fit (identify RUN.csv) takes it; --design "
                                 "writes FILE.csv alone")
        args.duration = DEFAULT_DURATION_S if args.duration is None else args.duration
        args.amplitude = DEFAULT_AMPLITUDE_V if args.amplitude is None else args.amplitude
        args.seed = 0 if args.seed is None else args.seed
        return _cmd_design(args)
    if args.run is None:
        raise UsageError("identify: give a run to fit (RUN.csv) or --design FILE.csv")
    for flag, v in (("--duration", args.duration), ("--amplitude", args.amplitude),
                    ("--seed", args.seed)):
        if v is not None:
            raise UsageError(f"{flag}: only --design takes it (a fit finds the experiment's "
                             "segments from the run's length)")
    if args.out is None:
        raise UsageError("--out: identify RUN.csv needs --out DIR for the twin and its report")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {args.out!r} exists and is not a directory")
    params = plant_arg(args.plant)
    # read_record's and the checks' messages name the file, its row and column
    rec = read_record(args.run, need=("volts", "pose"), allow=("volts", "pose", "ref",
                                                                  "true_pose"), params=params)
    try:
        bounds = segments(len(rec.t), params.dt)
    except ValueError as exc:
        raise ValueError(f"{rec.path}: {exc}") from None
    _check_excited(rec, bounds, params)
    log_stderr(f"identify: fitting a twin to {args.run} ({len(rec.t)} samples): the linear "
               "start, then up to 30 Levenberg–Marquardt iterations of 19 plants each "
               "(about 10–60 s on 2 cores)")
    idf = identify(rec, params, log=lambda m: log_stderr(f"  {m}"))
    out.mkdir(parents=True, exist_ok=True)
    twin_path = out / "twin.json"
    doc = idf.to_dict(nominal=params)
    doc["run"] = str(args.run)
    doc["twin"] = str(twin_path)
    # the report and figures first: a twin is written only with the report that judges it
    write_report(rec, idf, doc, out, str(twin_path), figures=not args.no_figures)
    write_json_atomic(out / "identify.json", doc)
    write_json_atomic(twin_path, idf.twin.to_dict())
    fp = doc["fit_percent"]
    print(f"twin: {twin_path} ({doc['seconds']['identify']:.1f} s, {doc['iterations']} "
          "iterations)")
    print("fit [%]      Z        θx       θy")
    for k in ("fitting", "validation"):
        print(f"{k:10s} " + " ".join(f"{fp[k][a]:8.3f}" for a in fp[k]))
    est = doc["parameters"]
    print("modes [Hz]  " + ", ".join(f"{est[f'omega_{a}']['value'] / 2 / np.pi:.3f}"
                                     for a in ("Z", "theta_x", "theta_y"))
          + f"; noise {est['noise_std']['value'] * 1e9:.3f} nm; alpha "
            f"{est['bw_alpha']['value']:.4f}")
    for w in idf.warnings:
        log_stderr(f"ztt: warning: {w} (see {out / 'identify.md'})")
    print(f"wrote twin.json, identify.json, identify.md under {out}/")
    return 0


def _check_excited(rec: Record, bounds: dict, params: StageParams) -> None:
    """Refuse a run in which an actuator never moves (nothing to fit its column with)."""
    a, b = bounds["multisine"][0], bounds["validation"][0]
    spread = rec.volts[a:b].std(axis=0)
    for j in range(3):
        if not spread[j] > 1e-3:
            raise ValueError(f"{rec.path}, column v{j + 1}: actuator {j + 1} is never "
                             f"excited (its voltage stays at {rec.volts[a, j]:g} V); allowed: "
                             "a run of `ztt identify --design`'s experiment, which drives "
                             "all three")


def add_parsers(sub: Any, simulate: Callable[[argparse.Namespace], int],
                plan: Callable[[argparse.Namespace], int]) -> None:
    """Add ``identify``, ``simulate`` and ``plan`` to the ``ztt`` subcommands.

    ``simulate`` and ``plan`` run them (:mod:`ztt.plan_command`, which the composition root
    imports when one of them runs: it pulls the ILC).
    """
    p = sub.add_parser("identify", help="a twin of your stage: write an identification "
                       "experiment (--design) or fit a twin to a run of it")
    p.add_argument("run", nargs="?", default=None, metavar="RUN.csv",
                   help="a run of the experiment (columns t, v1, v2, v3, Z_um, theta_x_urad, "
                        "theta_y_urad) to fit a twin to")
    p.add_argument("--design", default=None, metavar="FILE.csv",
                   help="write the experiment's voltages (t, v1, v2, v3) to FILE.csv")
    p.add_argument("--duration", type=float_arg(*DURATION_RANGE_S, unit="[s]"),
                   default=None,
                   help=f"stage time of the experiment [s], in [{DURATION_RANGE_S[0]:g}, "
                        f"{DURATION_RANGE_S[1]:g}] (default {DEFAULT_DURATION_S:g})")
    p.add_argument("--amplitude", type=float_arg(*AMPLITUDE_RANGE_V, unit="[V]"),
                   default=None,
                   help="peak of the largest hysteresis cycle about the bias [V], in "
                        f"[{AMPLITUDE_RANGE_V[0]:g}, {AMPLITUDE_RANGE_V[1]:g}] "
                        f"(default {DEFAULT_AMPLITUDE_V:g})")
    p.add_argument("--seed", type=int_arg(lo=0, hi=MAX_SEED), default=None,
                   help="seed of the multisine's phases and the validation signal (default 0)")
    p.add_argument("--plant", default=None, metavar="PLANT.json",
                   help="the stage's fixed parts (geometry, stroke, amplifier range, ADC) "
                        "as a --plant file; default the paper's")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="where the fit writes twin.json, identify.json, identify.md and "
                        "its figures")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=_cmd_identify)

    s = sub.add_parser("simulate", help="a virtual stage: play voltages open loop, or run a "
                       "closed loop, on a plant; write what its probes measure")
    s.add_argument("--plant", default=None, metavar="PLANT.json",
                   help="the plant (a --plant file, e.g. a twin.json); default the paper's")
    s.add_argument("--voltages", default=None, metavar="FILE.csv",
                   help="voltages to play open loop (columns t, v1, v2, v3)")
    s.add_argument("--reference", default=None, metavar="REF",
                   help="closed loop: a reference name (star, logo, spiral at their "
                        "calibration) or a CSV (t, Z_um, theta_x_urad, theta_y_urad)")
    s.add_argument("--speed", type=float_arg(*SPEED_RANGE), default=None,
                   help="closed loop: xK of a calibrated reference (default 1)")
    s.add_argument("--controller", default=None,
                   help=f"closed loop: {', '.join(SIM_CONTROLLERS)}")
    s.add_argument("--gains", default=None, metavar="FILE|default",
                   help="closed loop: gains file, or 'default' (the shipped tuned SMC-NDO); "
                        "default the paper's")
    s.add_argument("--feedforward", default=None, metavar="FF.csv",
                   help="closed loop: a feed-forward from `ztt plan` for this reference")
    s.add_argument("--seed", type=int_arg(lo=0), default=0, help="sensor-noise seed (default 0)")
    s.add_argument("--true-pose", action="store_true",
                   help="add the true pose (true_Z_um, ...), which only a simulator knows")
    s.add_argument("--out", required=True, metavar="RUN.csv",
                   help="the run's CSV; its summary goes beside it as RUN.json")
    s.set_defaults(func=simulate)

    q = sub.add_parser("plan", help="plan in a twin: a feed-forward for a reference, learned "
                       "by ILC in the noise-free twin before the stage runs it")
    q.add_argument("--plant", default=None, metavar="TWIN.json",
                   help="the twin (`ztt identify`'s twin.json, or any --plant file); default "
                        "the paper's stage")
    q.add_argument("--reference", required=True, metavar="REF",
                   help="a reference name (star, logo, spiral at their calibration) or a CSV")
    q.add_argument("--speed", type=float_arg(*SPEED_RANGE), default=1.0,
                   help="xK of a calibrated reference (default 1)")
    q.add_argument("--controller", default="smc_ndo",
                   help=f"the base: {', '.join(SIM_CONTROLLERS)} (default smc_ndo)")
    q.add_argument("--gains", default=None, metavar="FILE|default",
                   help="the base's gains file, or 'default' (the shipped tuned SMC-NDO); "
                        "default the paper's")
    q.add_argument("--out", required=True, metavar="DIR",
                   help="where feedforward.csv, plan.json and plan.png go")
    q.add_argument("--no-figures", action="store_true", help="skip plan.png")
    q.set_defaults(func=plan)
