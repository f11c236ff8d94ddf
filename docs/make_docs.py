"""Write the generated parts of the docs: ``docs/cli.md``, the env part of ``docs/env.md``, ...

``docs/cli.md`` is written whole from the ``ztt`` argument parser
(:func:`ztt.cli.build_parser`): every subcommand, its usage and every flag.
``docs/env.md`` keeps its hand-written text; the part between the two
``<!-- generated -->`` markers is rewritten from the docstrings of
:class:`ztt_env.envs.ZTTStageEnv` and :class:`ztt_env.envs.ZTTStageVectorEnv`.
The controllers' entry points of ``pyproject.toml`` are written from
:data:`baselines.CONTROLLERS`, and the README's result tables from the JSON
files of ``docs/results/`` (``benchmark.json`` of ``ztt bench``,
``scoreboard.json`` of ``ztt scoreboard``; after a new run, copy its file
there first).
``tests/test_docs.py`` checks both against the code, so after a change of a
flag or of the env docstring run, from the repository root::

    python docs/make_docs.py
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import re
from pathlib import Path

from baselines import CONTROLLERS
from baselines.gains_file import TUNED_SMC_NDO, tuned_smc_ndo
from ztt.cli import build_parser
from ztt.experiments.report import number_text
from ztt.extras import INSTALL, NEEDS
from ztt.scoreboard import score_table
from ztt_env.envs import ZTTStageEnv, ZTTStageVectorEnv

DOCS = Path(__file__).resolve().parent
BEGIN = ("<!-- generated from the env docstrings by `python docs/make_docs.py`: "
         "edit the docstrings -->")
END = "<!-- end of the generated part -->"

#: Words for the flags whose ``help`` is empty in the parser, by (command, flag).
FALLBACK_HELP = {
    ("info", "--seed"): "seed of the short open-loop run's sensor noise",
    ("sysid", "--seed"): "sensor-noise seed",
    ("sysid", "--out"): "output directory (default results/)",
    ("sysid", "--no-figures"): "skip the PNG figures",
    ("calibrate", "--references"): "comma-separated references to calibrate",
    ("eval", "--references"): "comma-separated test references",
    ("eval", "--no-figures"): "skip the PNG figures",
    ("tune", "--no-figures"): "skip the PNG figures",
    ("compare", "--no-figures"): "skip the PNG figures",
}


def subcommands(parser: argparse.ArgumentParser) -> dict[str, tuple[str, argparse.ArgumentParser]]:
    """Return ``{name: (one-line help, subparser)}`` of the ``ztt`` parser, in its order."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help or "" for a in sub._choices_actions}
    return {name: (helps.get(name, ""), p) for name, p in sub.choices.items()}


def flags(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """Return the actions of a subparser but ``--help`` (positionals first, as argparse)."""
    return [a for a in parser._actions if not isinstance(a, argparse._HelpAction)]


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _value(action: argparse.Action) -> str:
    if not action.option_strings:
        return "positional"
    if action.nargs == 0:
        return ""
    if action.choices:
        return "{" + ",".join(str(c) for c in action.choices) + "}"
    return action.metavar or action.dest.upper()


def _default(action: argparse.Action) -> str:
    d = action.default
    if action.required or d is None or d is False or d == argparse.SUPPRESS:
        return ""
    return f"`{d}`"


def cli_markdown() -> str:
    """Return the text of ``docs/cli.md``."""
    os.environ["COLUMNS"] = "88"  # argparse wraps the usage lines at the terminal width
    parser = build_parser()
    cmds = subcommands(parser)
    out = ["# The `ztt` command line", "",
           "Every subcommand and flag of `ztt`, written from its argument parser by "
           "`python docs/make_docs.py` (`tests/test_docs.py` checks that this page "
           "lists every one, and that every `ztt` command and flag named in the "
           "README and in docs/ exists). `ztt <command> --help` prints the same. "
           "Bad input prints one `ztt: error: ...` line and exits with status 2; an "
           "interrupted run exits with 130.", "",
           "| command | what it does |", "|---|---|"]
    out += [f"| [`ztt {n}`](#ztt-{n}) | {_cell(h)} |" for n, (h, _) in cmds.items()]
    out += ["", "## What needs an extra", "",
            "`make bench` installs the core (numpy, scipy, numba, gymnasium, matplotlib, "
            "tqdm); `make setup` or `make test` adds every extra. A command whose extra is "
            "missing prints one `ztt: error:` line naming the extra and the command that "
            "installs it, and exits with 2 (`tests/test_core_install.py` runs each row in "
            "a core-only install).", "",
            "| command | needs | why |", "|---|---|---|"]
    out += [f"| {_cell(c)} | {f'the `{e}` extra: `{INSTALL[e]}`' if e else 'the core only'} "
            f"| {_cell(why)} |" for c, e, why in NEEDS]
    for name, (help_text, sp) in cmds.items():
        out += ["", f"## `ztt {name}`", "", _cell(help_text[:1].upper() + help_text[1:]) + ".",
                "", "```text", sp.format_usage().strip(), "```", "",
                "| flag | value | default | meaning |", "|---|---|---|---|"]
        for a in flags(sp):
            flag = ", ".join(a.option_strings) or a.dest
            text = a.help or FALLBACK_HELP.get((name, flag), "")
            if a.required and a.option_strings:
                text = "required; " + text
            names = ", ".join(f"`{o}`" for o in a.option_strings) or f"`{a.dest}`"
            out.append(f"| {names} | {_cell(_value(a))} | {_default(a)} | {_cell(text)} |")
    return "\n".join(out) + "\n"


def _markdown_of_docstring(doc: str) -> str:
    """Turn a numpydoc/RST docstring body into Markdown (code spans and cross-references)."""
    text = inspect.cleandoc(doc)
    text = re.sub(r":[a-z]+:`~[\w.]*?\.(\w+)`", r"`\1`", text)  # :class:`~a.b.C` -> `C`
    text = re.sub(r":[a-z]+:`([^`]+)`", r"`\1`", text)  # :mod:`a.b` -> `a.b`
    return text.replace("``", "`")


def env_sections() -> list[str]:
    """Return the Markdown blocks made from the env docstrings, in page order.

    The first block is the single env's summary line, then one block per
    ``## Section`` of its docstring, then the vector env's description (its
    docstring up to ``Parameters``) under ``## The vector env``.
    """
    single = _markdown_of_docstring(ZTTStageEnv.__doc__ or "")
    summary, _, rest = single.partition("\n")
    blocks = [summary.strip()]
    for part in re.split(r"^## ", rest, flags=re.M)[1:]:
        title, _, body = part.partition("\n")
        blocks.append(f"## {title.strip()}\n\n{body.strip()}")
    vector = _markdown_of_docstring(ZTTStageVectorEnv.__doc__ or "")
    blocks.append("## The vector env\n\n" + vector.split("\nParameters\n")[0].strip())
    return blocks


def env_generated() -> str:
    """Return the generated part of ``docs/env.md``, markers included."""
    return "\n".join([BEGIN, "", "\n\n".join(env_sections()), "", END])


def write_env_md(path: Path) -> None:
    """Replace the generated part of ``path`` (between the markers) with :func:`env_generated`."""
    text = path.read_text(encoding="utf-8")
    head, sep, tail = text.partition(BEGIN)
    if not sep or END not in tail:
        raise SystemExit(f"{path}: no generated part (the markers {BEGIN!r} ... {END!r})")
    path.write_text(head + env_generated() + tail.split(END, 1)[1], encoding="utf-8")


#: The results the README's tables show, written by the commands that produce them:
#: ``ztt bench --out DIR`` (``DIR/benchmark.json``) and ``ztt scoreboard --out DIR``
#: (``DIR/scoreboard.json``), copied here.
RESULTS = DOCS / "results"
#: The README's generated tables: name -> the JSON file of :data:`RESULTS` it is made from.
README_TABLES = {"benchmark": "benchmark.json", "scoreboard": "scoreboard.json"}
#: The controllers of the README's benchmark table, as ``benchmark.json`` keys them.
BENCHMARK_ROWS = ("PID", "SMC-NDO")


def _table_begin(name: str) -> str:
    return (f"<!-- table from docs/results/{README_TABLES[name]}, written by "
            "`python docs/make_docs.py` -->")


TABLE_END = "<!-- end of the table -->"


def benchmark_table(data: dict) -> str:
    """Return the README's Table 3 rows: measured-pose RMSE of PID and SMC-NDO beside the paper.

    Parameters
    ----------
    data : dict
        A ``benchmark.json`` content (``ztt bench``).

    Returns
    -------
    str
        A Markdown table, per reference and controller: per axis the simulated RMSE,
        the paper's and their ratio (``x``); the PID rows are marked fitted when the
        run's calibration applies (its PID row is what ``ztt calibrate`` fits).
    """
    axes = ("Z", "theta_x", "theta_y")
    fitted = data.get("calibration", {}).get("applies", False)
    lines = ["| ref | ctrl | Z | paper | x | θx | paper | x | θy | paper | x |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for ref, per in data["tracking"].items():
        for key in BENCHMARK_ROWS:
            if key not in per or not per[key].get("paper_rmse"):
                continue
            row = per[key]
            label = f"{key} (fitted)" if key == "PID" and fitted else key
            cells = []
            for ax in axes:
                sim, pap = row["rmse_measured"][ax], row["paper_rmse"][ax]
                cells += [number_text(sim), number_text(pap), f"{sim / pap:.2f}"]
            lines.append(f"| {ref} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def readme_table(name: str, results: Path = RESULTS) -> str:
    """Return the README's generated table ``name`` from its JSON, markers included."""
    data = json.loads((results / README_TABLES[name]).read_text(encoding="utf-8"))
    table = (benchmark_table(data) if name == "benchmark"
             else score_table(data, {"nominal": "nom", "test": "test"}))
    return "\n".join([_table_begin(name), "", table, "", TABLE_END])


def write_readme_tables(path: Path, results: Path = RESULTS) -> None:
    """Replace each generated table of ``path`` (between its markers) from its JSON."""
    text = path.read_text(encoding="utf-8")
    for name in README_TABLES:
        head, sep, tail = text.partition(_table_begin(name))
        if not sep or TABLE_END not in tail:
            raise SystemExit(f"{path}: no generated table {name!r}")
        text = head + readme_table(name, results) + tail.split(TABLE_END, 1)[1]
    path.write_text(text, encoding="utf-8")


#: The header of the controllers' entry points in ``pyproject.toml``.
ENTRY_POINTS_HEADER = '[project.entry-points."ztt.controllers"]'


def entry_points_text() -> str:
    """Return the ``ztt.controllers`` entry points of ``pyproject.toml``, header included.

    One line per controller of :data:`baselines.CONTROLLERS` (whose names are
    each class's ``name``), then the
    shipped tuned SMC-NDO (:func:`baselines.gains_file.tuned_smc_ndo`).
    """
    lines = [ENTRY_POINTS_HEADER]
    lines += [f'{name} = "{cls.__module__}:{cls.__qualname__}"'
              for name, cls in CONTROLLERS.items()]
    # and the named gain sets the env takes as a base (an RL Zoo file names them)
    lines.append(f'{TUNED_SMC_NDO} = "{tuned_smc_ndo.__module__}:{tuned_smc_ndo.__name__}"')
    return "\n".join(lines) + "\n"


def write_entry_points(path: Path) -> None:
    """Replace the ``ztt.controllers`` table of ``path`` (up to its blank line)."""
    text = path.read_text(encoding="utf-8")
    head, sep, tail = text.partition(ENTRY_POINTS_HEADER + "\n")
    if not sep:
        raise SystemExit(f"{path}: no {ENTRY_POINTS_HEADER} table")
    rest = tail.split("\n\n", 1)[1] if "\n\n" in tail else ""
    path.write_text(head + entry_points_text() + "\n" + rest, encoding="utf-8")


if __name__ == "__main__":
    (DOCS / "cli.md").write_text(cli_markdown(), encoding="utf-8")
    write_env_md(DOCS / "env.md")
    write_entry_points(DOCS.parent / "pyproject.toml")
    write_readme_tables(DOCS.parent / "README.md")
    print(f"wrote {DOCS / 'cli.md'}, the generated part of {DOCS / 'env.md'}, the "
          "controllers' entry points of pyproject.toml and the README's result tables")
