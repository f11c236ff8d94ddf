"""The user docs against the code: commands and flags, the env docstring, shapes, snippets.

The examples themselves run in CI (``.ci/run``, each with ``--quick``); here
only their form is checked.
"""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

from ztt.cli import build_parser
from ztt_env.calibration import default_calibration
from ztt_env.envs import ZTTStageEnv
from ztt_env.protocol import MOVES_BAND, SPEED_BANDS, TEST_SPEEDS
from ztt_env.references import REFERENCE_NAMES, SHAPE_OPTIONS, load_reference

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
USER_DOCS = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
#: The design studies and measurements behind the user pages (docs/reports/).
REPORTS = sorted((DOCS / "reports").glob("*.md"))
#: Programs other than ``ztt`` whose flags the docs name (not checked).
OTHER_PROGRAMS = ("python", "make", "pip", "pytest", ".venv/", "benchmarks/", "createdb",
                  "ruff", "git", ".ci/")
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
SPAN = re.compile(r"`([^`]+)`")
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)


#: Most lines of the user law of docs/extending.md: a law of your own fits in 60 lines.
MAX_LAW_LINES = 60


def _make_docs():
    spec = importlib.util.spec_from_file_location("make_docs", DOCS / "make_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MAKE_DOCS = _make_docs()


def _parser_flags() -> dict[str, set[str]]:
    """Return ``{subcommand: its flags}`` of the ``ztt`` parser (``--help`` included)."""
    return {name: {"--help", "-h", *(s for a in MAKE_DOCS.flags(sp) for s in a.option_strings)}
            for name, (_, sp) in MAKE_DOCS.subcommands(build_parser()).items()}


FLAGS = _parser_flags()


def _check_command(snippet: str, where: str, problems: list[str]) -> str | None:
    """Check a ``ztt ...`` snippet; return its subcommand (None: ``ztt --help``, a placeholder)."""
    words = snippet.split()
    sub = words[1] if len(words) > 1 and not words[1].startswith(("-", "<")) else None
    if sub is not None and sub not in FLAGS:
        problems.append(f"{where}: `{snippet}`: no subcommand {sub!r}")
        return None
    for flag in FLAG.findall(snippet):
        if flag != "--help" and (sub is None or flag not in FLAGS[sub]):
            problems.append(f"{where}: `{snippet}`: ztt {sub or ''} has no flag {flag}")
    return sub


def _paragraphs(text: str) -> list[tuple[int, str]]:
    """Split Markdown prose (fences blanked out) into paragraphs, list items and table rows."""
    out, start, buf = [], 1, []
    for i, line in enumerate(text.split("\n"), 1):
        new_item = re.match(r"\s*(?:[-*]|\d+\.)\s|\|", line) is not None  # or a table row
        if not line.strip() or new_item or line.startswith("#"):
            if buf:
                out.append((start, " ".join(buf)))
            buf, start = ([line] if line.strip() else []), i
        else:
            buf.append(line)
    if buf:
        out.append((start, " ".join(buf)))
    return out


def doc_problems(path: Path) -> list[str]:
    """Every ``ztt`` command or ``--flag`` of one Markdown file that the parser lacks."""
    text = path.read_text(encoding="utf-8")
    problems: list[str] = []
    for m in FENCE.finditer(text):
        line0 = text[:m.start()].count("\n") + 2
        for k, line in enumerate(m.group(2).replace("\\\n", " ").split("\n")):
            line = re.sub(r"\s#.*$", "", line.strip().removeprefix("$ "))
            line = re.sub(r"^python -m ztt\.cli\b", "ztt", line)
            if line.startswith("ztt "):
                _check_command(line, f"{path.name}:{line0 + k}", problems)
    prose = FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), text)
    heading: set[str] = set()
    other = False
    for line, para in _paragraphs(prose):
        where = f"{path.name}:{line}"
        # a bare --flag belongs to a ztt command named before it in the paragraph (else
        # in the section's heading, else to any), unless the program named last in the
        # section is another one
        named: set[str] = set()
        for span in (s.strip() for s in SPAN.findall(para)):
            span = re.sub(r"^python -m ztt\.cli\b", "ztt", span)
            if span == "ztt" or span.startswith("ztt "):
                sub = _check_command(span, where, problems)
                named |= {sub} if sub else set()
                other = False
            elif span.startswith(OTHER_PROGRAMS):
                other = True
            elif span.startswith("--") and not other:
                allowed = named or heading or set(FLAGS)
                for flag in FLAG.findall(span):
                    if not any(flag in FLAGS[c] for c in allowed):
                        problems.append(f"{where}: `{span}`: no flag {flag} in "
                                        f"{', '.join('ztt ' + c for c in sorted(allowed))}")
        if para.startswith("#"):
            heading = {w.split()[1] for w in SPAN.findall(para)
                       if w.startswith("ztt ") and w.split()[1] in FLAGS}
            other = False
    return problems


@pytest.mark.parametrize("path", USER_DOCS + REPORTS, ids=lambda p: p.name)
def test_every_ztt_command_and_flag_in_the_docs_exists(path: Path) -> None:
    problems = doc_problems(path)
    assert not problems, "\n".join(problems)


def test_the_doc_check_finds_a_wrong_flag(tmp_path: Path) -> None:
    doc = tmp_path / "x.md"
    doc.write_text("Run `ztt tune smc_ndo --trials 5`, then `--gains` and `ztt bnch`.\n\n"
                   "`python benchmarks/x.py --anything` is not ztt's.\n\n"
                   "```bash\nztt bench --quick \\\n    --speeed 5\n```\n")
    problems = doc_problems(doc)
    assert len(problems) == 4, problems
    assert "--trials" in problems[1] and "--speeed" in problems[0] and "bnch" in problems[3]


def test_cli_md_lists_every_command_and_flag() -> None:
    text = (DOCS / "cli.md").read_text(encoding="utf-8")
    sections = re.split(r"^## ", text, flags=re.M)[1:]
    by_name = {s.split("`")[1].split()[1]: s for s in sections}
    assert sorted(by_name) == sorted(FLAGS), "run python docs/make_docs.py"
    for name, flags in FLAGS.items():
        missing = [f for f in flags - {"-h", "--help"} if f"`{f}`" not in by_name[name]]
        assert not missing, f"docs/cli.md, ztt {name}: {missing} (run python docs/make_docs.py)"


def test_env_md_holds_the_env_docstrings_verbatim() -> None:
    text = (DOCS / "env.md").read_text(encoding="utf-8")
    for block in MAKE_DOCS.env_sections():
        assert block in text, f"docs/env.md lacks (run python docs/make_docs.py):\n{block}"
    assert MAKE_DOCS.env_generated() in text
    titles = [b.split("\n")[0] for b in MAKE_DOCS.env_sections()[1:]]
    for title in ("Action Space", "Observation Space", "Rewards", "Starting State",
                  "Episode End", "Arguments", "Version History"):
        assert f"## {title}" in titles


def _sections(text: str) -> dict[str, str]:
    return {s.split("`")[1]: s for s in re.split(r"^## ", text, flags=re.M)[1:]
            if s.startswith("`")}


def test_references_md_has_every_shape_its_options_and_a_figure() -> None:
    text = (DOCS / "references.md").read_text(encoding="utf-8")
    sections = _sections(text)
    assert sorted(sections) == sorted(REFERENCE_NAMES)
    for name in REFERENCE_NAMES:
        for option in SHAPE_OPTIONS[name]:
            assert f"`{option}`" in sections[name], (name, option)
        figures = re.findall(r"\]\((figures/reference_\w+\.png)\)", sections[name])
        assert figures, name
        for fig in figures:
            assert (DOCS / fig).is_file(), \
                f"{fig}: run python docs/figures/make_reference_figures.py"


def test_references_md_numbers_are_those_of_the_code() -> None:
    text = (DOCS / "references.md").read_text(encoding="utf-8")
    for name, entry in default_calibration()["references"].items():
        row = next(line for line in text.split("\n") if line.startswith(f"| {name} |"))
        for k in TEST_SPEEDS:  # the path at each test speed: the duration divided by k
            assert f"{entry['duration_s'] / k:.2f}" in row, (name, k, row)
    for band in (*SPEED_BANDS, MOVES_BAND):
        row = next(line for line in text.split("\n") if line.startswith(f"| `{band.name}` |"))
        assert f"{band.min_freq:g}–{band.max_freq:g}" in row and f"{band.min_scale:g}" in row


def test_extending_md_snippets_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every Python block runs in one namespace; a block opened ``python file=NAME.py`` is
    a module of the user's package: written as ``NAME.py`` on the path, imported by the
    blocks after it."""
    text = (DOCS / "extending.md").read_text(encoding="utf-8")
    blocks = [(m.group(0).split("\n", 1)[0], m.group(2)) for m in FENCE.finditer(text)
              if m.group(1) == "python"]
    assert len(blocks) >= 6
    if any("stable_baselines3" in b for _, b in blocks):
        pytest.importorskip("stable_baselines3")
    monkeypatch.syspath_prepend(str(tmp_path))
    from ztt_env.loop import registry

    # the page registers a controller by name: for this test only
    monkeypatch.setattr(registry, "_IN_PROCESS", dict(registry._IN_PROCESS))
    namespace: dict = {"__name__": "extending_md"}
    files = []
    for head, block in blocks:
        name = re.search(r"file=(\w+\.py)", head)
        if name:
            (tmp_path / name.group(1)).write_text(block, encoding="utf-8")
            files.append(block)
        else:
            exec(compile(block, "docs/extending.md", "exec"), namespace)  # noqa: S102
    assert namespace["ctrl"].name == "stiff_pid"
    assert files and all(len(b.splitlines()) <= MAX_LAW_LINES for b in files)
    assert namespace["runs"].diverged.tolist() == [False] * 3  # the user law in a batch


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_has_a_docstring_and_quick_and_out_flags(path: Path) -> None:
    source = path.read_text(encoding="utf-8")
    tree = ast.parse(source)
    doc = ast.get_docstring(tree)
    assert doc and "What it shows" in doc and "--quick" in doc, path.name
    flags = {a.value for node in ast.walk(tree) if isinstance(node, ast.Call)
             and getattr(node.func, "attr", "") == "add_argument"
             for a in node.args if isinstance(a, ast.Constant)}
    assert {"--quick", "--out"} <= flags, path.name
    assert len(source.splitlines()) <= 90, f"{path.name}: keep an example short"


def test_there_are_examples() -> None:
    assert len(EXAMPLES) >= 6


def _allowed(message: str) -> list[str]:
    tail = message.split("allowed: ", 1)[1]
    return [x.strip() for x in re.split(r",| or ", tail.split(";")[0]) if x.strip()]


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"reference": "circle"}, "reference"),
    ({"reference_split": "test"}, "reference_split"),
    ({"reward_pose": "both"}, "reward_pose"),
    ({"render_mode": "human"}, "render_mode"),
    ({"base_controller": "lqr"}, "controller"),
    ({"reference_options": {"kind": "steps"}}, "kind"),
])
def test_env_errors_list_each_allowed_value_once_in_one_format(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError) as err:
        ZTTStageEnv(**kwargs)
    message = str(err.value)
    value = next(iter(kwargs.values()))
    value = value["kind"] if isinstance(value, dict) else value
    assert message.startswith(f"unknown {field} {value!r}; allowed: "), message
    items = _allowed(message)
    assert "[" not in message and len(items) == len(set(items)), message


def test_reference_errors_list_each_name_once() -> None:
    with pytest.raises(ValueError) as err:
        load_reference("circle")
    items = _allowed(str(err.value))
    assert items[:len(REFERENCE_NAMES)] == list(REFERENCE_NAMES)
    assert len(items) == len(set(items)), str(err.value)


def test_random_is_not_offered_as_a_fixed_reference() -> None:
    env = ZTTStageEnv(episode_duration=0.05, control_decimation=100)
    with pytest.raises(ValueError) as err:
        env.reset(options={"reference": "circle"})
    assert "random" not in _allowed(str(err.value))
    assert np.isfinite(env.reset(seed=0)[0]).all()


def test_the_controllers_entry_points_are_written_from_baselines() -> None:
    """``pyproject.toml`` registers exactly :data:`baselines.CONTROLLERS`, each under its
    class's ``name``, and each class's law is a module of ``baselines`` (or the zero law)."""
    from baselines import CONTROLLERS
    from ztt_env.loop.codegen import ZERO_LAW

    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert MAKE_DOCS.entry_points_text() in text, "run python docs/make_docs.py"
    assert all(cls.name == name for name, cls in CONTROLLERS.items())
    assert all(cls.law == ZERO_LAW or cls.law.startswith("baselines.")
               for cls in CONTROLLERS.values())


def test_the_readme_result_tables_are_written_from_their_json() -> None:
    """The README's benchmark and score tables are those ``docs/make_docs.py`` writes from
    ``docs/results/*.json``, the files ``ztt bench`` and ``ztt scoreboard`` wrote."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for name in MAKE_DOCS.README_TABLES:
        assert MAKE_DOCS.readme_table(name) in readme, (
            f"README's {name} table is not docs/results' (run python docs/make_docs.py)")


def test_the_benchmark_json_holds_the_papers_numbers_beside_its_own() -> None:
    """The benchmark table's paper columns are Table 3 of the paper's JSON and its x column
    the ratio of the two: the file is a ``ztt bench`` run of the full protocol."""
    import json

    from ztt_env.paper import paper_results

    data = json.loads((DOCS / "results" / "benchmark.json").read_text(encoding="utf-8"))
    assert not data.get("quick") and data.get("seeds") == [0, 1, 2, 3, 4]
    table3 = paper_results()["table3_rmse"]
    rows = 0
    for ref, per in data["tracking"].items():
        for key in MAKE_DOCS.BENCHMARK_ROWS:
            assert per[key]["paper_rmse"] == pytest.approx(table3[ref][key], rel=1e-12)
            rows += 1
    assert rows == 6


def test_the_scoreboard_json_scores_are_the_means_of_its_cells() -> None:
    """Each score of ``docs/results/scoreboard.json`` is the mean over references and axes of
    its cells' ratios (docs/model.md §7), recomputed here; the run is the full protocol."""
    import json

    data = json.loads((DOCS / "results" / "scoreboard.json").read_text(encoding="utf-8"))
    p = data["protocol"]
    assert data["complete"] and p["comparable"] and not p["quick"]
    assert p["noise_seeds"] == [0, 1, 2, 3, 4] and p["n_test_plants"] == 20
    assert p["speeds"] == list(TEST_SPEEDS)
    for s in data["scores"]:
        cells = [c for c in data["cells"] if (c["entry"], c["speed"], c["plants"])
                 == (s["entry"], s["speed"], s["plants"])]
        assert sorted(c["reference"] for c in cells) == sorted(s["references"])
        vals = [c["ratio"][a] for c in cells for a in ("Z", "theta_x", "theta_y")]
        want = None if None in vals else sum(vals) / len(vals)
        assert (s["score"] is None) == (want is None)
        if want is not None:
            assert s["score"] == pytest.approx(want, rel=1e-12)


#: Largest user page of docs/ [bytes]: what it is, how to use it, what it gets; design
#: studies and their measurements go to docs/reports/.
MAX_USER_PAGE = 12 * 1024
#: User pages still over :data:`MAX_USER_PAGE`, each moving its studies to docs/reports/
#: on its own line of work (docs/cli.md is written whole from the parser).
LONG_PAGES = {"cli.md", "tuning.md", "benchmark.md", "model.md"}


def test_user_pages_are_short_and_reports_are_apart() -> None:
    """Every user page but :data:`LONG_PAGES` is at most 12 KiB, and each report is linked
    from a user page."""
    long = [f"{p.name}: {p.stat().st_size} bytes" for p in DOCS.glob("*.md")
            if p.name not in LONG_PAGES and p.stat().st_size > MAX_USER_PAGE]
    assert not long, long
    linked = "".join(p.read_text(encoding="utf-8") for p in USER_DOCS)
    assert REPORTS and all(f"docs/reports/{p.name}" in linked for p in REPORTS)
    for p in REPORTS:  # a report's figures are one level up
        for fig in re.findall(r"\]\(([^)]+\.png)\)", p.read_text(encoding="utf-8")):
            assert (p.parent / fig).is_file(), f"{p.name}: {fig}"


def test_the_doc_command_runner_knows_every_command() -> None:
    """`.ci/doc_commands.py` runs every README and examples/README command; its tables of
    quick variants and skips name only commands that are still in the text, and each quick
    variant is a command the text itself names."""
    spec = importlib.util.spec_from_file_location("doc_commands",
                                                  ROOT / ".ci" / "doc_commands.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = "\n".join(p.read_text() for p in mod.DOCS)
    found = [c for p in mod.DOCS for c in mod.commands(p.read_text())]
    keys = {mod._key(k, c) for k, c in found}
    assert {k for k, _ in found} == {"bash", "python"}
    for table in (mod.QUICK, mod.SKIP, mod.BUDGET_S):
        assert set(table) <= keys, set(table) - keys
    for quick in mod.QUICK.values():
        assert f"`{quick}`" in text, quick  # the text gives the quick variant
    assert "source .venv/bin/activate" in keys  # the quick start says how to run the tools


def test_the_user_law_of_extending_md_is_tuned_and_scored_by_name(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The law of docs/extending.md, registered by name (``register_controller``), runs in
    ``ztt tune`` (its gains' declared ranges) and in ``ztt scoreboard --entries``."""
    pytest.importorskip("optuna")
    import json

    from ztt.cli import main
    from ztt_env.loop import registry

    text = (DOCS / "extending.md").read_text(encoding="utf-8")
    head, block = next((m.group(0).split("\n", 1)[0], m.group(2)) for m in FENCE.finditer(text)
                       if "file=pi_notch.py" in m.group(0).split("\n", 1)[0])
    (tmp_path / "pi_notch.py").write_text(block, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    law = importlib.import_module("pi_notch")
    monkeypatch.setitem(registry._IN_PROCESS, "pi_notch", law.PINotch)
    tiny = ["--references", "2", "--plants", "2", "--validation", "2", "--validation-plants",
            "2", "--top-k", "2", "--no-figures", "--no-progress"]
    assert main(["tune", "pi_notch", "--n-trials", "2", *tiny, "--out",
                 str(tmp_path / "tune")]) == 0
    tuned = json.loads((tmp_path / "tune" / "gains.json").read_text())
    assert set(tuned["gains"]["pi_notch"]) == {"kp", "ki", "q"}
    assert main(["scoreboard", "--quick", "--entries", "pi_notch,smc_ndo", "--references",
                 "logo", "--speeds", "5", "--nominal-only", "--no-figures", "--no-progress",
                 "--out", str(tmp_path / "sb")]) == 0
    data = json.loads((tmp_path / "sb" / "scoreboard.json").read_text())
    assert {e["name"] for e in data["entries"]} == {"pi_notch", "smc_ndo"}
