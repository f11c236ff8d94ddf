"""The ``ztt`` command line (composition root).

Subcommands::

    ztt bench      the paper's four experiments beside its numbers (the main job)
    ztt sysid      the chirp identification alone
    ztt calibrate  fit the evaluation references' durations/amplitudes to Table 3's PID row
    ztt info       the plant summary and a short open-loop run
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main", "build_parser"]


def _log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _check_out_dir(out: str) -> None:
    """Fail before any run if ``--out`` names an existing file."""
    if Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"--out {out!r} exists and is not a directory")


def _cmd_info(args: argparse.Namespace) -> int:
    from ztt.summary import plant_summary

    print(plant_summary(seed=args.seed))
    return 0


def _params(args: argparse.Namespace):
    from ztt.experiments.bench import load_plant_file
    from ztt_env import StageParams

    return StageParams() if args.plant is None else load_plant_file(args.plant)


def _cmd_bench(args: argparse.Namespace) -> int:
    from ztt.experiments.bench import (
        BenchConfig,
        load_gains_file,
        parse_controllers,
        parse_references,
        run_bench,
        write_outputs,
    )
    from ztt.experiments.report import text_report

    _check_out_dir(args.out)
    cfg = BenchConfig(
        references=parse_references(args.references),
        controllers=parse_controllers(args.controllers),
        gains=load_gains_file(args.gains) if args.gains else {},
        seed=args.seed, params=_params(args), plant_file=args.plant, quick=args.quick,
        calibration=args.calibration,
    )
    out = run_bench(cfg, log=_log)
    files = write_outputs(out, args.out, figures=not args.no_figures)
    print(text_report(out.data))
    n_png = sum(1 for p in files if p.suffix == ".png")
    print(f"\nwrote benchmark.json, benchmark.md and {n_png} PNG figures under {args.out}/")
    return 0 if out.complete else 130


def _cmd_sysid(args: argparse.Namespace) -> int:
    from ztt.experiments.bench import BenchOutcome
    from ztt.experiments.files import write_text_atomic
    from ztt.experiments.report import text_report
    from ztt.experiments.sysid import run_sysid
    from ztt_env import __version__

    _check_out_dir(args.out)
    res = run_sysid(_params(args), args.seed, sweep_s=args.sweep, amplitude_v=args.amplitude)
    if res.probe_out_count:
        _log(f"warning: a probe left its range on {res.probe_out_count} samples; lower "
             f"--amplitude (now {args.amplitude} V) for an FRF of the linear range")
    data = {"sysid": res.to_dict(), "seed": args.seed, "version": __version__}
    out = BenchOutcome(data=data, sysid=res, complete=True)
    write_text_atomic(Path(args.out) / "sysid.json", json.dumps(out.data, indent=2) + "\n")
    if not args.no_figures:
        from ztt.experiments.figures import write_figures

        write_figures(out, args.out)
    print(text_report(out.data))
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from ztt.experiments.calibrate import calibrate, write_calibration
    from ztt_env.calibration import calibration_path

    refs = [r.strip() for r in args.references.split(",") if r.strip()]
    data = calibrate(_params(args), seed=args.seed, references=refs, tol=args.tol, log=_log)
    path = write_calibration(data, args.out or calibration_path())
    print(f"{'reference':10s} {'T [s]':>8s} {'Z [um]':>8s} {'θx [urad]':>10s} {'θy [urad]':>10s}"
          "   PID sim/paper (Z, θx, θy)")
    for name, e in data["references"].items():
        a = e["amplitude"]
        print(f"{name:10s} {e['duration_s']:8.2f} {a['Z_um']:8.3f} {a['theta_x_urad']:10.2f} "
              f"{a['theta_y_urad']:10.2f}   " + " ".join(f"{x:.3f}" for x in e["ratio"].values()))
    print(f"wrote {path} ({data['calibration_id']})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``ztt`` command."""
    parser = argparse.ArgumentParser(
        prog="ztt", description="ztt: the simulated ZΘxΘy piezo stage of the paper. "
        "`ztt bench` reproduces the paper's experiments beside its numbers.")
    sub = parser.add_subparsers(dest="command", required=True)

    p_info = sub.add_parser("info", help="print the plant summary and a short open-loop run")
    p_info.add_argument("--seed", type=int, default=0)
    p_info.set_defaults(func=_cmd_info)

    p_bench = sub.add_parser("bench", help="run the paper benchmark (sysid, resolution, "
                             "tracking, hysteresis) and write results")
    p_bench.add_argument("--references", default="star,logo,spiral",
                         help="comma-separated reference names and/or CSV paths "
                              "(columns t, Z_um, theta_x_urad, theta_y_urad)")
    p_bench.add_argument("--controllers", default="pid,smc,smc_ndo",
                         help="comma-separated: pid, smc, smc_ndo")
    p_bench.add_argument("--gains", default=None, help="JSON file of gains per controller "
                         "(e.g. from the tuner); default the paper's Table 2")
    p_bench.add_argument("--plant", default=None, help="JSON file of StageParams fields")
    p_bench.add_argument("--calibration", default=None,
                         help="calibration file (default the packaged one)")
    p_bench.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    p_bench.add_argument("--quick", action="store_true",
                         help="short references (a smoke run; numbers not comparable)")
    p_bench.add_argument("--out", default="results", help="output directory (default results/)")
    p_bench.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p_bench.set_defaults(func=_cmd_bench)

    p_sys = sub.add_parser("sysid", help="chirp identification: FRF and second-order fits")
    p_sys.add_argument("--plant", default=None, help="JSON file of StageParams fields")
    p_sys.add_argument("--seed", type=int, default=0)
    p_sys.add_argument("--sweep", type=float, default=10.0, help="sweep per actuator [s]")
    p_sys.add_argument("--amplitude", type=float, default=0.5, help="chirp amplitude [V]")
    p_sys.add_argument("--out", default="results")
    p_sys.add_argument("--no-figures", action="store_true")
    p_sys.set_defaults(func=_cmd_sysid)

    p_cal = sub.add_parser("calibrate", help="fit reference durations/amplitudes to Table 3's "
                           "PID row and write the calibration file")
    p_cal.add_argument("--references", default="star,logo,spiral")
    p_cal.add_argument("--plant", default=None, help="JSON file of StageParams fields")
    p_cal.add_argument("--seed", type=int, default=0)
    p_cal.add_argument("--tol", type=float, default=0.02, help="relative tolerance per cell")
    p_cal.add_argument("--out", default=None,
                       help="output file (default: the packaged ztt_env/data/calibration.json)")
    p_cal.set_defaults(func=_cmd_calibrate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``ztt`` command line; return the exit code.

    Bad input (unknown reference or controller, missing file, invalid gains)
    prints one ``ztt: error: ...`` line and returns 2.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as exc:
        print(f"ztt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
