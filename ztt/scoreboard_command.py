"""``ztt scoreboard`` and its aliases ``ztt compare`` and ``ztt eval``: options and their parsing.

The work is the library's, :mod:`ztt.scoreboard`; this module turns the
options into its entries and configuration, and names the flag in every
error (``ztt: error: --speeds: ...``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from baselines.gains_file import DEFAULT_GAINS
from ztt.args import UsageError, check_out_dir, in_flag, int_arg
from ztt.scoreboard import (
    DEFAULT_ILC_BASE,
    DEFAULT_SELECTORS,
    ILC_BASES,
    ILC_SPEEDS,
    ILC_TRIALS,
    SELECTORS,
    ScoreboardConfig,
    agent_entries,
    base_entries,
    default_entries,
    own_controllers,
    run_and_report,
    tuned_comparison,
)
from ztt_env import StageParams
from ztt_env.calibration import load_calibration
from ztt_env.console import log_stderr
from ztt_env.protocol import TEST_REFERENCES, TEST_SPEEDS
from ztt_env.references import load_reference

__all__ = ["parse_entries", "parse_speeds", "parse_references", "add_parsers"]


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
    allowed = SELECTORS + own_controllers()  # and registered controllers of your own
    for x in items:
        if x.lower().replace("-", "_") not in allowed:
            raise ValueError(f"--entries: unknown entry {x!r}; allowed: {', '.join(allowed)}")
    keys = {x.lower().replace("-", "_") for x in items}
    return [s for s in allowed if s in keys]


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


def _scoreboard_config(args: argparse.Namespace, entries: list, notes: list[str]):

    return ScoreboardConfig(entries=entries, references=args.parsed_references,
                            speeds=args.parsed_speeds, nominal_only=args.nominal_only,
                            quick=args.quick, calibration=args.calibration, notes=notes,
                            nominal=args.parsed_plant)


def _scoreboard_inputs(args: argparse.Namespace, out: str) -> None:
    """Check the options every scoreboard command shares, before anything is loaded or run."""
    check_out_dir(out)
    with in_flag("--speeds"):
        args.parsed_speeds = (list(TEST_SPEEDS) if args.speeds is None
                              else parse_speeds(args.speeds))
    with in_flag("--calibration"):
        cal = load_calibration(args.calibration)
    with in_flag("--references"):
        args.parsed_references = parse_references(args.references, cal)
    args.parsed_plant = None
    if args.plant is not None:
        with in_flag("--plant"):
            args.parsed_plant = StageParams.from_file(args.plant)


def _run_scoreboard(args: argparse.Namespace, entries: list, notes: list[str], out: str) -> int:

    done = run_and_report(_scoreboard_config(args, entries, notes), out,
                          figure=not args.no_figures, progress=not args.no_progress, log=log_stderr)
    return 0 if done else 130


def _cmd_scoreboard(args: argparse.Namespace) -> int:

    _scoreboard_inputs(args, args.out)
    explicit = args.entries is not None
    with in_flag("--entries"):
        selectors = parse_entries(args.entries) if explicit else list(DEFAULT_SELECTORS)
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
                                  ilc_speeds=ilc_speeds, notes=notes,
                                  agent_names=args.name)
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
        agents = agent_entries(args.agent, names=args.name)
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
    p.add_argument("--plant", default=None, metavar="PLANT.json",
                   help="the nominal plant (a --plant file, e.g. a `ztt identify` twin); the "
                        "test plants are drawn around it; default the paper's stage")
    p.add_argument("--quick", action="store_true",
                   help="shortened references, nominal noise seed 0 and 2 test plants (a smoke "
                        "run; numbers not comparable)")
    p.add_argument("--calibration", default=None,
                   help="calibration file (`ztt calibrate`); default the packaged one")
    p.add_argument("--out", default=out, help=f"output directory ({out_help})")
    p.add_argument("--no-figures", action="store_true", help="skip scoreboard.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parsers(sub: Any) -> None:
    """Add ``scoreboard``, ``compare`` and ``eval`` to the subcommands ``sub``."""
    p = sub.add_parser("scoreboard", help="every entry (baselines, tuned gains, agents, ILC) on "
                       "the test protocol: one table, its JSON and a heat map")
    p.add_argument("--entries", default=None, metavar="LIST",
                   help="comma-separated: pid, smc, smc_ndo (paper gains), tuned, agent, ilc, "
                        "twin (default all but twin, which fits a twin of every plant and "
                        "learns a plan per cell; a missing shipped file is then skipped with "
                        "a note)")
    p.add_argument("--gains", action="append", default=None, metavar="FILE|default",
                   help="tuned gains (a `ztt tune` gains.json, or 'default': the shipped "
                        "file); repeat for several")
    p.add_argument("--agent", action="append", default=None, metavar="DIR|default",
                   help="a residual agent (a `ztt train` directory, or 'default': the shipped "
                        "one; an SB3 agent needs the rl extra, a linear one does not); "
                        "repeat for several")
    p.add_argument("--name", action="append", default=None, metavar="NAME",
                   help="the row name of each --agent, in order (default: the agent's "
                        "directory name; the shipped agent: its own, e.g. smc_ndo+linear)")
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
    e.add_argument("--name", action="append", default=None, metavar="NAME",
                   help="the row name of each --agent, in order (default: the agent's "
                        "directory name; the shipped agent: its own, e.g. smc_ndo+linear)")
    _scoreboard_options(e, "results/eval", "default results/eval")
    e.set_defaults(func=_cmd_eval)
