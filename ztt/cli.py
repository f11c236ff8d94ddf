"""The ``ztt`` command line (composition root).

Subcommands::

    ztt bench      the paper's four experiments beside its numbers (the main job)
    ztt sysid      the chirp identification alone
    ztt calibrate  fit what the paper leaves free (durations, amplitudes, sine frequency)
                   to its PID rows
    ztt scoreboard every entry (baselines, tuned gains, agents, ILC) on the test protocol
                   (``ztt compare`` and ``ztt eval`` are its aliases for tuned gains and agents)
    ztt info       the plant summary and a short open-loop run
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from baselines.gains_file import DEFAULT_GAINS, read_gains
from ztt.agent_commands import add_parsers as add_agent_parsers
from ztt.args import ArgumentParser, UsageError, float_arg, in_flag, int_arg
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
from ztt.experiments.scoreboard import (
    DEFAULT_ILC_BASE,
    ILC_BASES,
    ILC_SPEEDS,
    ILC_TRIALS,
    SELECTORS,
    ScoreboardConfig,
    agent_entries,
    base_entries,
    default_entries,
    parse_entries,
    parse_speeds,
    run_and_report,
    tuned_comparison,
)
from ztt.experiments.scoreboard import parse_references as parse_scoreboard_references
from ztt.experiments.sysid import SWEEP_RANGE_S, SWEEP_S, run_sysid
from ztt.extras import missing_extra
from ztt.summary import plant_summary
from ztt.tune_command import add_parsers as add_tune_parsers
from ztt_env import StageParams, __version__
from ztt_env.calibration import SPEED_RANGE, load_calibration
from ztt_env.console import log_stderr
from ztt_env.files import write_json_atomic
from ztt_env.protocol import TEST_REFERENCES, TEST_SPEEDS

__all__ = ["main", "build_parser"]


def _check_out_dir(out: str) -> None:
    """Fail before any run if ``--out`` names an existing file."""
    if Path(out).exists() and not Path(out).is_dir():
        raise UsageError(f"--out: {out!r} exists and is not a directory")


def _cmd_info(args: argparse.Namespace) -> int:
    print(plant_summary(seed=args.seed))
    return 0


def _params(args: argparse.Namespace) -> StageParams:
    if args.plant is None:
        return StageParams()
    with in_flag("--plant"):
        return load_plant_file(args.plant)


def _cmd_bench(args: argparse.Namespace) -> int:
    _check_out_dir(args.out)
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
    _check_out_dir(args.out)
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
    _check_out_dir(args.out)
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


def _scoreboard_config(args: argparse.Namespace, entries: list, notes: list[str]):

    return ScoreboardConfig(entries=entries, references=args.parsed_references,
                            speeds=args.parsed_speeds, nominal_only=args.nominal_only,
                            quick=args.quick, calibration=args.calibration, notes=notes)


def _scoreboard_inputs(args: argparse.Namespace, out: str) -> None:
    """Check the options every scoreboard command shares, before anything is loaded or run."""
    _check_out_dir(out)
    with in_flag("--speeds"):
        args.parsed_speeds = (list(TEST_SPEEDS) if args.speeds is None
                              else parse_speeds(args.speeds))
    with in_flag("--calibration"):
        cal = load_calibration(args.calibration)
    with in_flag("--references"):
        args.parsed_references = parse_scoreboard_references(args.references, cal)


def _run_scoreboard(args: argparse.Namespace, entries: list, notes: list[str], out: str) -> int:

    done = run_and_report(_scoreboard_config(args, entries, notes), out,
                          figure=not args.no_figures, progress=not args.no_progress, log=log_stderr)
    return 0 if done else 130


def _cmd_scoreboard(args: argparse.Namespace) -> int:

    _scoreboard_inputs(args, args.out)
    explicit = args.entries is not None
    with in_flag("--entries"):
        selectors = parse_entries(args.entries) if explicit else list(SELECTORS)
    notes: list[str] = []
    ilc_speeds = None
    if args.ilc_speeds.strip().lower() != "all":
        ilc_speeds = parse_speeds(args.ilc_speeds, flag="--ilc-speeds")
    run_speeds = args.parsed_speeds  # checked by _scoreboard_inputs
    if ilc_speeds is not None and "ilc" in selectors and not any(
            abs(k - r) < 1e-9 for k in ilc_speeds for r in run_speeds):
        if ilc_speeds != list(ILC_SPEEDS) or explicit:
            raise UsageError(f"--ilc-speeds: none of {args.ilc_speeds} is in --speeds "
                             f"{','.join(f'{k:g}' for k in run_speeds)}; allowed: speeds of "
                             "--speeds, or all")
        selectors = [s for s in selectors if s != "ilc"]
        notes.append(f"ilc: skipped (it learns at x{', x'.join(f'{k:g}' for k in ilc_speeds)}"
                     " by default, none of them in --speeds; --ilc-speeds all to run it)")
    with in_flag("--entries"):  # the library's messages name --gains, --agent and --ilc-*
        entries = default_entries(selectors, args.gains or [], args.agent or [],
                                  explicit=explicit, ilc_base=args.ilc_base,
                                  ilc_trials=(ILC_TRIALS if args.ilc_trials is None
                                              else args.ilc_trials), quick=args.quick,
                                  ilc_speeds=ilc_speeds, notes=notes)
    return _run_scoreboard(args, entries, notes, args.out)


def _cmd_compare(args: argparse.Namespace) -> int:
    first = args.gains[0]
    # beside the gains file; the shipped file ('default') is not the user's: results/compare
    out = args.out or ("results/compare" if first == DEFAULT_GAINS else str(Path(first).parent))
    _scoreboard_inputs(args, out)
    with in_flag("--gains"):  # the library's messages name --controller
        entries = tuned_comparison(args.controller, args.gains)
    return _run_scoreboard(args, entries, [], out)


def _cmd_eval(args: argparse.Namespace) -> int:

    _scoreboard_inputs(args, args.out)
    with in_flag("--agent"):
        agents = agent_entries(args.agent)
    return _run_scoreboard(args, base_entries(agents) + agents, [], args.out)


def _scoreboard_options(p: argparse.ArgumentParser, out: str | None, out_help: str) -> None:
    """Add the options that ``scoreboard``, ``compare`` and ``eval`` share."""
    p.add_argument("--references", default=",".join(TEST_REFERENCES),
                   help="comma-separated test references and/or CSV files (columns t, Z_um, "
                        "theta_x_urad, theta_y_urad; run at their own timing, shown at x1); "
                        f"default {','.join(TEST_REFERENCES)}")
    p.add_argument("--speeds", "--speed", default=None, metavar="K,...",
                   help="speed factors in [1, 100] (xK divides the calibrated duration by K); "
                        f"default {','.join(f'{k:g}' for k in TEST_SPEEDS)}")
    p.add_argument("--nominal-only", action="store_true", help="skip the randomised test plants")
    p.add_argument("--quick", action="store_true",
                   help="shortened references, nominal noise seed 0 and 2 test plants (a smoke "
                        "run; numbers not comparable)")
    p.add_argument("--calibration", default=None,
                   help="calibration file (`ztt calibrate`); default the packaged one")
    p.add_argument("--out", default=out, help=f"output directory ({out_help})")
    p.add_argument("--no-figures", action="store_true", help="skip scoreboard.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_scoreboard_parsers(sub: Any) -> None:
    p = sub.add_parser("scoreboard", help="every entry (baselines, tuned gains, agents, ILC) on "
                       "the test protocol: one table, its JSON and a heat map")
    p.add_argument("--entries", default=None, metavar="LIST",
                   help="comma-separated: pid, smc, smc_ndo (paper gains), tuned, agent, ilc "
                        "(default all; a missing shipped file is then skipped with a note)")
    p.add_argument("--gains", action="append", default=None, metavar="FILE|default",
                   help="tuned gains (a `ztt tune` gains.json, or 'default': the shipped "
                        "file); repeat for several")
    p.add_argument("--agent", action="append", default=None, metavar="DIR|default",
                   help="a residual agent (a `ztt train` directory, or 'default': the shipped "
                        "one; an SB3 agent needs the rl extra, a linear one does not); "
                        "repeat for several")
    p.add_argument("--ilc-base", default=DEFAULT_ILC_BASE, metavar="BASE",
                   help=f"base of the ILC entry: {', '.join(ILC_BASES)} (tuned: SMC-NDO with "
                        "the shipped tuned gains; the others with the paper's gains; "
                        f"default {DEFAULT_ILC_BASE})")
    p.add_argument("--ilc-speeds", default=",".join(f"{k:g}" for k in ILC_SPEEDS),
                   metavar="K,...|all",
                   help="speeds the ILC entry learns at (default "
                        f"{','.join(f'{k:g}' for k in ILC_SPEEDS)}: at x1 it stays at the "
                        "sensor-noise floor of the tuned base and takes most of the time; "
                        "'all': every speed of --speeds)")
    p.add_argument("--ilc-trials", type=int_arg(lo=1), default=None, metavar="N",
                   help=f"learning trials per plant of the ILC entry (default {ILC_TRIALS})")
    _scoreboard_options(p, "results/scoreboard", "default results/scoreboard")
    p.set_defaults(func=_cmd_scoreboard)

    c = sub.add_parser("compare", help="alias of `ztt scoreboard` with the paper's gains and "
                       "tuned gains of one controller (and SMC-NDO, the ratios' reference)")
    c.add_argument("--gains", action="append", required=True, metavar="FILE|default",
                   help="gains.json written by `ztt tune`, or 'default' (the shipped tuned "
                        "SMC-NDO gains); repeat for several")
    c.add_argument("--controller", default="smc_ndo", help="controller in the gains file")
    _scoreboard_options(c, None, "default: the first gains file's directory "
                                 "(results/compare for --gains default)")
    c.set_defaults(func=_cmd_compare)

    e = sub.add_parser("eval", help="alias of `ztt scoreboard` with residual agents and their "
                       "base controllers")
    e.add_argument("--agent", action="append", required=True, metavar="DIR|default",
                   help="agent directory (from ztt train), or 'default' (the shipped one)")
    _scoreboard_options(e, "results/eval", "default results/eval")
    e.set_defaults(func=_cmd_eval)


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
    _add_scoreboard_parsers(sub)
    add_agent_parsers(sub)
    add_tune_parsers(sub)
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
