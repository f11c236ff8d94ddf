"""The ``ztt`` command line (composition root).

Subcommands::

    ztt bench      the paper's four experiments beside its numbers (the main job)
    ztt sysid      the chirp identification alone
    ztt calibrate  fit what the paper leaves free (durations, amplitudes, sine frequency)
                   to its PID rows
    ztt scoreboard every entry (baselines, tuned gains, agents, ILC) on the test protocol
                   (``ztt compare`` and ``ztt eval`` are its aliases for tuned gains and agents)
    ztt info       the plant summary and a short open-loop run
    ztt identify   a twin of a stage: the identification experiment, and the fit to a run of it
    ztt simulate   a virtual stage: voltages open loop, or a closed loop, on any plant
    ztt plan       a feed-forward for a reference, learned by ILC in a twin
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from baselines.gains_file import read_gains
from ztt.agent_commands import add_parsers as add_agent_parsers
from ztt.args import ArgumentParser, check_out_dir, float_arg, in_flag, int_arg
from ztt.experiments.agent_rows import check_agent_paths
from ztt.experiments.bench import (
    BenchConfig,
    BenchOutcome,
    load_plant_file,
    parse_controllers,
    parse_experiments,
    parse_references,
    run_bench,
    write_outputs,
)
from ztt.experiments.calibrate import (
    TOL,
    calibrate,
    check_calibration_references,
    write_calibration,
)
from ztt.experiments.figures import write_figures
from ztt.experiments.report import text_report
from ztt.experiments.sysid import SWEEP_RANGE_S, SWEEP_S, run_sysid
from ztt.extras import missing_extra
from ztt.scoreboard_command import add_parsers as add_scoreboard_parsers
from ztt.summary import plant_summary
from ztt.tune_command import add_parsers as add_tune_parsers
from ztt.twin_commands import add_parsers as add_twin_parsers
from ztt_env import StageParams, __version__
from ztt_env.calibration import SPEED_RANGE, load_calibration
from ztt_env.console import log_stderr
from ztt_env.files import write_json_atomic

__all__ = ["main", "build_parser"]


def _cmd_info(args: argparse.Namespace) -> int:
    print(plant_summary(seed=args.seed))
    return 0


def _params(args: argparse.Namespace) -> StageParams:
    if args.plant is None:
        return StageParams()
    with in_flag("--plant"):
        return load_plant_file(args.plant)


def _cmd_bench(args: argparse.Namespace) -> int:
    check_out_dir(args.out)
    if args.agent:  # one-line errors (missing rl extra, missing path) before any run
        with in_flag("--agent"):
            check_agent_paths(args.agent)
    with in_flag("--references"):
        references = parse_references(args.references)
    with in_flag("--controllers"):
        controllers = parse_controllers(args.controllers)
    with in_flag("--experiments"):
        experiments = parse_experiments(args.experiments)
    gains = {}
    if args.gains is not None:
        with in_flag("--gains"):
            gains = {k: g.to_dict() for k, g in read_gains(args.gains).items()}
    if args.calibration is not None:
        with in_flag("--calibration"):
            load_calibration(args.calibration)
    cfg = BenchConfig(
        references=references, controllers=controllers, gains=gains,
        seed=args.seed, seeds=args.seeds, speed=args.speed, params=_params(args),
        plant_file=args.plant, quick=args.quick, calibration=args.calibration,
        experiments=experiments, agents=list(args.agent or []),
    )
    out = run_bench(cfg, log=log_stderr)
    files = write_outputs(out, args.out, figures=not args.no_figures)
    print(text_report(out.data))
    n_png = sum(1 for p in files if p.suffix == ".png")
    print(f"\nwrote benchmark.json, benchmark.md and {n_png} PNG figures under {args.out}/")
    return 0 if out.complete else 130


def _cmd_sysid(args: argparse.Namespace) -> int:
    check_out_dir(args.out)
    res = run_sysid(_params(args), args.seed, sweep_s=args.sweep, amplitude_v=args.amplitude)
    if res.probe_out_count:
        log_stderr(f"warning: a probe left its range on {res.probe_out_count} samples; lower "
             f"--amplitude (now {args.amplitude} V) for an FRF of the linear range")
    data = {"sysid": res.to_dict(), "seed": args.seed, "version": __version__}
    out = BenchOutcome(data=data, sysid=res, complete=True)
    write_json_atomic(Path(args.out) / "sysid.json", out.data)
    if not args.no_figures:
        write_figures(out, args.out)
    print(text_report(out.data))
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    check_out_dir(args.out)
    refs = [r.strip() for r in args.references.split(",") if r.strip()]
    with in_flag("--references"):
        check_calibration_references(refs)
    data = calibrate(_params(args), references=refs, tol=args.tol, log=log_stderr)
    path = write_calibration(data, args.out)
    print(f"{'reference':9s} {'T [s]':>7s} {'Z [um]':>7s} {'θx [urad]':>9s} {'θy [urad]':>9s}"
          "  PID sim/paper (Z, θx, θy)")
    for name, e in data["references"].items():
        a = e["amplitude"]
        print(f"{name:9s} {e['duration_s']:7.2f} {a['Z_um']:7.3f} {a['theta_x_urad']:9.2f} "
              f"{a['theta_y_urad']:9.2f}  " + " ".join(f"{x:.3f}" for x in e["ratio"].values()))
    h = data["hysteresis"]
    print(f"hysteresis sine {h['frequency_hz']:.5f} Hz  PID sim/paper "
          + " ".join(f"{x:.3f}" for x in h["ratio"].values()))
    print(f"wrote {path} ({data['calibration_id']}); use it with "
          f"`ztt bench --calibration {path}`")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from ztt.plan_command import cmd_simulate  # the subcommand's module pulls the ILC

    return cmd_simulate(args)


def _cmd_plan(args: argparse.Namespace) -> int:
    from ztt.plan_command import cmd_plan  # the subcommand's module pulls the ILC

    return cmd_plan(args)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``ztt`` command."""
    parser = ArgumentParser(
        prog="ztt", description="ztt: the simulated ZΘxΘy piezo stage of the paper. "
        "`ztt bench` reproduces the paper's experiments beside its numbers.")
    sub = parser.add_subparsers(dest="command", required=True)

    p_info = sub.add_parser("info", help="print the plant summary and a short open-loop run")
    p_info.add_argument("--seed", type=int_arg(lo=0), default=0,
                        help="sensor-noise seed of the open-loop run (default 0)")
    p_info.set_defaults(func=_cmd_info)

    p_bench = sub.add_parser("bench", help="run the paper benchmark (sysid, resolution, "
                             "tracking, hysteresis) and write results")
    p_bench.add_argument("--references", default="star,logo,spiral",
                         help="comma-separated reference names and/or CSV paths "
                              "(columns t, Z_um, theta_x_urad, theta_y_urad)")
    p_bench.add_argument("--controllers", default="pid,smc,smc_ndo",
                         help="comma-separated: pid, smc, smc_ndo")
    p_bench.add_argument("--gains", default=None, help="JSON file of gains per controller "
                         "(e.g. from the tuner), or 'default' for the shipped tuned SMC-NDO "
                         "gains; default the paper's Table 2")
    p_bench.add_argument("--plant", default=None, help="JSON file of StageParams fields")
    p_bench.add_argument("--calibration", default=None,
                         help="calibration file written by `ztt calibrate` "
                              "(OUT/calibration.json); default the packaged one")
    p_bench.add_argument("--seed", type=int_arg(lo=0), default=0,
                         help="first sensor-noise seed (the figures use it)")
    p_bench.add_argument("--seeds", type=int_arg(lo=1), default=None,
                         help="noise seeds per tracking cell, seed..seed+N-1 (default 5; "
                              "--quick: 1)")
    p_bench.add_argument("--speed", type=float_arg(*SPEED_RANGE), default=1.0,
                         help="track the calibrated references at xK (duration / K), "
                              "K in [1, 100]; the paper's values are at x1")
    p_bench.add_argument("--quick", action="store_true",
                         help="short references (a smoke run; numbers not comparable)")
    p_bench.add_argument("--experiments", default="sysid,resolution,tracking,hysteresis",
                         help="comma-separated subset of sysid, resolution, tracking, "
                              "hysteresis (default all)")
    p_bench.add_argument("--agent", action="append", default=None, metavar="PATH",
                         help="a residual agent (a `ztt train` directory, or 'default'): "
                              "its tracking rows beside its base controller's, not in "
                              "Table 3; repeat for several (an SB3 agent needs the rl extra; a "
                              "linear one, as the shipped default, runs on the core install)")
    p_bench.add_argument("--out", default="results", help="output directory (default results/)")
    p_bench.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p_bench.set_defaults(func=_cmd_bench)

    p_sys = sub.add_parser("sysid", help="chirp identification: FRF and second-order fits")
    p_sys.add_argument("--plant", default=None, help="JSON file of StageParams fields")
    p_sys.add_argument("--seed", type=int_arg(lo=0), default=0, help="sensor-noise seed")
    p_sys.add_argument("--sweep", type=float_arg(*SWEEP_RANGE_S, unit="[s]"), default=SWEEP_S,
                       help=f"sweep per actuator [s], in [{SWEEP_RANGE_S[0]:g}, "
                            f"{SWEEP_RANGE_S[1]:g}] (default {SWEEP_S:g})")
    p_sys.add_argument("--amplitude", type=float_arg(0.0, lo_open=True, unit="[V]"),
                       default=0.5, help="chirp amplitude [V] (default 0.5)")
    p_sys.add_argument("--out", default="results")
    p_sys.add_argument("--no-figures", action="store_true")
    p_sys.set_defaults(func=_cmd_sysid)

    p_cal = sub.add_parser("calibrate", help="fit reference durations/amplitudes and the "
                           "hysteresis frequency to the paper's PID rows; write "
                           "OUT/calibration.json")
    p_cal.add_argument("--references", default="star,logo,spiral")
    p_cal.add_argument("--plant", default=None, help="JSON file of StageParams fields")
    p_cal.add_argument("--tol", type=float_arg(0.0, lo_open=True), default=TOL,
                       help="stop when a fixed-point step moves every parameter less than this")
    p_cal.add_argument("--out", default="results",
                       help="output directory (default results/); the packaged file is "
                            "regenerated with --out ztt_env/data from the repository root")
    p_cal.set_defaults(func=_cmd_calibrate)
    add_scoreboard_parsers(sub)
    add_agent_parsers(sub)
    add_tune_parsers(sub)
    add_twin_parsers(sub, simulate=_cmd_simulate, plan=_cmd_plan)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``ztt`` command line; return the exit code.

    Bad input (a flag's bad value, an unknown reference or controller, a
    missing file, invalid gains) prints one ``ztt: error: ...`` line that
    names the flag (:mod:`ztt.args`) and returns 2; so does a command whose
    optional extra is not installed (one line naming the extra and the command
    that installs it, :mod:`ztt.extras`).
    """
    parser = build_parser()
    args = None
    try:
        args = parser.parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)  # recorded by `ztt tune`
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as exc:  # a UsageError of the parser too
        log_stderr(f"ztt: error: {exc}")
        return 2
    except ModuleNotFoundError as exc:  # an optional extra the command needs (ztt.extras)
        message = missing_extra(exc, getattr(args, "command", None))
        if message is None:
            raise
        log_stderr(f"ztt: error: {message}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
