"""The ``ztt`` command line (composition root)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["main", "build_parser"]


def _cmd_info(args: argparse.Namespace) -> int:
    from ztt.summary import plant_summary

    print(plant_summary(seed=args.seed))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``ztt`` command."""
    parser = argparse.ArgumentParser(prog="ztt", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="print the plant summary and a short open-loop run")
    p_info.add_argument("--seed", type=int, default=0)
    p_info.set_defaults(func=_cmd_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``ztt`` command line; return the exit code."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
