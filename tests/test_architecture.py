"""The package's import graph, read with ``ast``: layers go one way and nothing imports in a loop.

docs/architecture.md draws the layers. Each room (a package, or the env's task
layer inside ``ztt_env``) may import only the rooms listed for it below; the
graph of imports between the project's modules has no cycle. An import inside
a function is kept for what is slow to import or optional (:data:`HEAVY`); every
other import is at module level, where a reader finds a module's dependencies.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ztt_env", "baselines", "tuning", "agents", "ztt")

#: What each room may import (besides itself). ``sim`` is ``ztt_env`` without its
#: task layer ``ztt_env.envs``: the plant, references, metrics and the compiled loop.
ALLOWED: dict[str, set[str]] = {
    "sim": set(),
    "envs": {"sim"},
    "baselines": {"sim"},
    "tuning": {"sim", "baselines"},
    "agents": {"sim", "envs", "baselines"},
    "ztt": {"sim", "envs", "baselines", "tuning", "agents"},
}


def room(module: str) -> str:
    """The room of a dotted module name."""
    if module == "ztt_env.envs" or module.startswith("ztt_env.envs."):
        return "envs"
    top = module.split(".")[0]
    return "sim" if top == "ztt_env" else top


def _module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the project's packages under ``root``: dotted name -> file."""
    return {_module_name(p, root): p for pkg in PACKAGES for p in (root / pkg).rglob("*.py")}


def project_imports(path: Path, module: str,
                    typing: bool = False) -> list[tuple[str, int, bool]]:
    """Every import of a project module in one file: (target, line, at module level).

    ``typing``: also the imports under ``if TYPE_CHECKING:`` (not run, but a loop of
    them is still two modules that need each other).
    """
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = {id(n) for n in tree.body}
    typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[:len(base) - node.level + (1 if is_pkg else 0)]
                targets = [".".join(base + ([node.module] if node.module else []))]
            else:
                targets = [node.module or ""]
            # ``from pkg import submodule`` imports the submodule too
            targets += [f"{targets[0]}.{a.name}" for a in node.names]
        else:
            continue
        if id(node) in typing_only and not typing:  # not imported at run time
            continue
        for t in targets:
            if t.split(".")[0] in PACKAGES:
                out.append((t, node.lineno, id(node) in top))
    return out


def _graph(root: Path = ROOT, typing: bool = False) -> tuple[dict[str, set[str]], list[str]]:
    """The import graph of the modules under ``root``, and its upward imports (messages).

    ``typing``: with the imports under ``TYPE_CHECKING``.
    """
    mods = _modules(root)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    upward = []
    for m, p in mods.items():
        for target, line, _ in project_imports(p, m, typing):
            if target not in mods:  # ``from pkg import name``: the name is not a module
                continue
            if room(target) != room(m) and room(target) not in ALLOWED[room(m)]:
                upward.append(f"{p.relative_to(root)}:{line} ({room(m)}) imports {target} "
                              f"({room(target)})")
            if target != m:
                edges[m].add(target)
    return edges, upward


def test_no_import_runs_upward() -> None:
    _, upward = _graph()
    assert not upward, "\n".join(upward)


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return found


def _package_parents(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """The graph without the edge from a package's ``__init__`` to its own submodules.

    ``pkg/__init__.py`` re-exporting ``pkg.sub`` while ``pkg.sub`` imports a
    sibling ``pkg.other`` (which runs ``pkg/__init__`` first) is how Python
    packages work, not a loop of the code; every other edge counts.
    """
    return {m: {t for t in ts if not t.startswith(m + ".")} for m, ts in edges.items()}


def test_no_import_loop() -> None:
    """No loop, counting the imports under ``TYPE_CHECKING`` (annotations too are a need)."""
    edges, _ = _graph(typing=True)
    loops = _cycles(_package_parents(edges))
    assert not loops, "import loops: " + "; ".join(" <-> ".join(c) for c in loops)


#: A made-up project with one of each fault: an upward import (the simulator imports
#: ``baselines``), an import loop (``baselines.pid`` <-> ``baselines.smc``, one of its
#: edges a relative import), a function-level import of a light package (``json``) and
#: one of the project (``baselines.gains`` importing ``ztt_env.plant`` in a function);
#: beside them what is allowed: ``baselines`` importing the simulator, ``optuna`` in a
#: function, an import under ``TYPE_CHECKING`` and ``ztt.cli`` importing in a function.
_BAD_PROJECT = {
    "ztt_env/__init__.py": "",
    "ztt_env/plant.py": "import numpy\n\nfrom baselines.pid import law\n",
    "ztt_env/params.py": "X = 1\n",
    "baselines/__init__.py": "",
    "baselines/pid.py": "from ztt_env import params\nfrom baselines.smc import other\n\n"
                        "def law():\n    return 0\n",
    "baselines/smc.py": "from typing import TYPE_CHECKING\n\nfrom .pid import law\n\n"
                        "if TYPE_CHECKING:\n    from ztt import cli\n\n"
                        "def other():\n    return law()\n",
    "baselines/gains.py": "def read():\n    import json\n    import optuna\n"
                          "    from ztt_env import plant\n    return json, optuna, plant\n",
    "ztt/__init__.py": "",
    "ztt/cli.py": "def main():\n    from baselines import gains\n    return gains\n",
}


def test_the_checker_reports_each_fault_of_a_bad_project(tmp_path: Path) -> None:
    """The checks themselves, on a small package with known faults (:data:`_BAD_PROJECT`)."""
    for rel, text in _BAD_PROJECT.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    edges, upward = _graph(tmp_path)
    assert upward == ["ztt_env/plant.py:3 (sim) imports baselines.pid (baselines)"]
    assert _cycles(_package_parents(edges)) == [["baselines.pid", "baselines.smc"]]
    assert "ztt" not in {room(t) for t in edges["baselines.smc"]}  # TYPE_CHECKING: not run
    assert "ztt.cli" in _graph(tmp_path, typing=True)[0]["baselines.smc"]  # ... but a need
    assert _function_level_imports(project=False, root=tmp_path) == [
        "baselines/gains.py:2 imports json inside a function"]
    assert _function_level_imports(project=True, root=tmp_path) == [
        "baselines/gains.py:4 imports ztt_env.plant inside a function"]
    assert room("ztt_env.envs.task") == "envs" and room("ztt_env.loop.kernels") == "sim"


@pytest.mark.parametrize("module", ["ztt_env", "ztt_env.loop", "ztt_env.envs"])
def test_the_simulator_imports_nothing_above_it(module: str) -> None:
    """Importing the simulator (and the env's task layer) loads no package above it."""
    import subprocess
    import sys

    code = (f"import sys, {module}; bad = [m for m in sys.modules if m.split('.')[0] in "
            "('baselines', 'tuning', 'agents', 'ztt')]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       check=False)
    assert r.returncode == 0, r.stdout + r.stderr


#: Packages outside the project that a function may import: optional extras (the core
#: install runs without them) or slow to import where only a few functions need them.
HEAVY = (
    "torch", "stable_baselines3", "tensorboard",  # the rl and tensorboard extras
    "optuna", "sqlalchemy",  # the tune extra
    "matplotlib",  # about 0.5 s to import; only the figures need it
    "scipy.signal",  # about 1 s to import (it loads scipy.stats); only the chirp identification
)
#: Project packages that ``ztt`` may import inside a function: ``agents`` pulls torch and
#: SB3 (the rl extra) as it trains or loads an agent, and ``ztt --help`` and ``ztt bench``
#: without ``--agent`` load none of it (tests/test_bench_agent.py).
HEAVY_PROJECT = ("agents",)
#: The composition root, which may import a subcommand's module when the subcommand runs.
COMPOSITION_ROOT = "ztt.cli"
def _function_imports(path: Path) -> list[tuple[str, int]]:
    """Every import inside a function body of one file: (what it imports, line).

    ``from pkg import name`` gives ``pkg.name`` (a submodule or a name of
    ``pkg``); a relative import, always of the project, gives ``"."``.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: list[tuple[str, int]] = []
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if isinstance(node, ast.Import):
                out += [(a.name, node.lineno) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                out += [("." if node.level else f"{node.module}.{a.name}", node.lineno)
                        for a in node.names]
    return sorted(set(out), key=lambda x: (x[1], x[0]))  # nested functions: walked twice


def _names(module: str, names: tuple[str, ...]) -> bool:
    return any(module == n or module.startswith(n + ".") for n in names)


def _function_level_imports(project: bool, root: Path = ROOT) -> list[str]:
    """Function-level imports of project modules (``project``) or of others, against the rule."""
    bad = []
    for m, p in sorted(_modules(root).items()):
        for target, line in _function_imports(p):
            is_project = target == "." or target.split(".")[0] in PACKAGES
            if is_project != project:
                continue
            ok = (m == COMPOSITION_ROOT or (room(m) == "ztt" and _names(target, HEAVY_PROJECT))
                  if project else _names(target, HEAVY))
            if not ok:
                bad.append(f"{p.relative_to(root)}:{line} imports {target} inside a function")
    return bad


def test_project_modules_are_imported_at_module_level() -> None:
    """Only the composition root, and ``ztt`` for ``agents``, import the project in a function."""
    bad = _function_level_imports(project=True)
    assert not bad, "\n".join(bad)


def test_a_function_imports_only_heavy_optional_packages() -> None:
    """An import in a function is of a package of :data:`HEAVY`; the rest go to module level."""
    bad = _function_level_imports(project=False)
    assert not bad, "\n".join(bad)


def test_the_function_import_check_sees_one(tmp_path: Path) -> None:
    """The checker itself, on a made-up file: the imports inside functions, nested ones once."""
    f = tmp_path / "m.py"
    f.write_text("import json\n\ndef f():\n    import optuna\n    from ztt_env import files\n"
                 "    def g():\n        from . import x\n")
    assert _function_imports(f) == [("optuna", 4), ("ztt_env.files", 5), (".", 7)]
    assert _names("matplotlib.pyplot", HEAVY) and not _names("matplotlibx", HEAVY)


def test_the_command_line_parser_loads_no_heavy_package() -> None:
    """``ztt --help`` builds the whole parser and loads none of :data:`HEAVY` (it stays fast)."""
    import subprocess
    import sys

    code = (f"import sys; from ztt import cli; cli.build_parser(); heavy = {HEAVY!r}; "
            "bad = [m for m in sys.modules if any(m == h or m.startswith(h + '.') "
            "for h in heavy)]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       check=False)
    assert r.returncode == 0, r.stdout + r.stderr


#: The rooms of ``agents`` (docs/architecture.md): the packages ``agents.linear`` and
#: ``agents.rl``, and the shared modules beside them.
AGENTS_ROOMS = ("agents.linear", "agents.rl")
#: What each room of ``agents`` may import of the others (besides itself and the shared
#: modules), and the shared module that may import a room.
AGENTS_ALLOWED: dict[str, set[str]] = {"shared": set(), "agents.linear": set(),
                                       "agents.rl": set()}
AGENTS_SHARED_ABOVE = {"agents.store": {"agents.linear"}}
#: The packages only ``agents.rl`` imports (a linear agent runs without them).
RL_ONLY = ("torch", "stable_baselines3")


def _agents_room(module: str) -> str:
    return next((r for r in AGENTS_ROOMS if module == r or module.startswith(r + ".")), "shared")


def _module_level_imports(path: Path) -> list[tuple[str, int]]:
    """The imports at the top level of one file (any package): (what it imports, line)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in tree.body:
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            out.append((node.module or "", node.lineno))
    return out


def test_the_rooms_of_agents_import_as_documented() -> None:
    """``agents.linear`` and ``agents.rl`` do not import each other, the shared modules
    neither (but ``agents.store``: ``agents.linear``), and only ``agents.rl`` imports torch
    or stable-baselines3 at module level."""
    bad = []
    for m, p in _modules().items():
        if room(m) != "agents":
            continue
        own = _agents_room(m)
        allowed = AGENTS_ALLOWED[own] | AGENTS_SHARED_ABOVE.get(m, set())
        for target, line, _ in project_imports(p, m):
            other = _agents_room(target) if room(target) == "agents" else "shared"
            if other not in ("shared", own) and other not in allowed:
                bad.append(f"{p.relative_to(ROOT)}:{line} ({own}) imports {target} ({other})")
        if own != "agents.rl":
            bad += [f"{p.relative_to(ROOT)}:{line} imports {t} outside agents.rl"
                    for t, line in _module_level_imports(p) if _names(t, RL_ONLY)]
    assert not bad, "\n".join(bad)


#: Longest module of the project's packages [lines].
MAX_MODULE_LINES = 800
#: Longest function [lines, ``def`` to its last line]; a compiled kernel may be longer
#: if a comment in it says why it stays whole (a comment line with "stays whole").
MAX_FUNCTION_LINES = 100
#: Known excesses, each with its reason (none at present).
KNOWN_EXCESS: dict[str, str] = {}


def _compiled(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any("njit" in ast.unparse(d) or "jit" in ast.unparse(d) for d in fn.decorator_list)


def _excesses(root: Path = ROOT) -> list[str]:
    """Modules over :data:`MAX_MODULE_LINES` and functions over :data:`MAX_FUNCTION_LINES`."""
    out = []
    for _, p in sorted(_modules(root).items()):
        rel = p.relative_to(root).as_posix()
        text = p.read_text(encoding="utf-8")
        lines = text.splitlines()
        if len(lines) > MAX_MODULE_LINES:
            out.append(rel)
        for fn in ast.walk(ast.parse(text)):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            size = fn.end_lineno - fn.lineno + 1
            whole = _compiled(fn) and any(
                "#" in ln and "stays whole" in ln for ln in lines[fn.lineno - 1:fn.end_lineno])
            if size > MAX_FUNCTION_LINES and not whole:
                out.append(f"{rel}:{fn.name}")
    return out


def test_modules_and_functions_stay_short() -> None:
    """No module over 800 lines, no function over 100 (but a compiled kernel that says why)."""
    bad = [f"{x} is too long" for x in _excesses() if x not in KNOWN_EXCESS]
    assert not bad, "\n".join(bad)


def test_the_known_excesses_are_still_there() -> None:
    """:data:`KNOWN_EXCESS` lists only what is still too long (a fixed one leaves the list)."""
    found = set(_excesses())
    stale = [x for x in KNOWN_EXCESS if x not in found]
    assert not stale, f"no longer too long, remove from KNOWN_EXCESS: {stale}"


def test_the_size_check_sees_a_long_function_and_the_kernel_that_says_why(
        tmp_path: Path) -> None:
    """The checker itself: a long function is reported, a long compiled one with the comment
    is not, a long compiled one without it is, and so is a long module."""
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "ztt_env").mkdir()
    (tmp_path / "ztt_env" / "a.py").write_text(
        "def long():\n" + body
        + "\n@njit(cache=True)\ndef kernel():\n    # stays whole: state in registers\n" + body
        + "\n@njit(cache=True)\ndef bare():\n" + body
        + "".join("\n" for _ in range(MAX_MODULE_LINES)))
    assert _excesses(tmp_path) == ["ztt_env/a.py", "ztt_env/a.py:long", "ztt_env/a.py:bare"]


#: Words of particular laws, which the compiled loop (``ztt_env.loop``) never names: it is
#: written once for any law (docs/architecture.md), the laws live in ``baselines``.
LAW_WORDS = ("pid", "smc", "ndo", "hysteresis", "residual")
#: Where ``ztt_env.loop`` may use one of them: (file, function, word). ``simulate`` keeps its
#: public argument ``residual`` (an effort added to the law's, e.g. a learned policy's).
LAW_WORD_EXCEPTIONS = {("ztt_env/loop/closed_loop.py", "simulate", "residual")}


def _law_words(path: Path, rel: str) -> list[str]:
    """The law words in one file's names, strings and comments, outside the exceptions."""
    text = path.read_text(encoding="utf-8")
    spans = {fn.name: (fn.lineno, fn.end_lineno) for fn in ast.walk(ast.parse(text))
             if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef))}
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type not in (tokenize.NAME, tokenize.STRING, tokenize.COMMENT):
            continue
        split = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", tok.string)  # camelCase: two words
        for word in {w.lower() for w in re.split(r"[^A-Za-z0-9]+", split)} & set(LAW_WORDS):
            line = tok.start[0]
            if not any((rel, fn, word) in LAW_WORD_EXCEPTIONS and lo <= line <= hi
                       for fn, (lo, hi) in spans.items()):
                out.append(f"{rel}:{line} names {word!r}")
    return out


def test_the_compiled_loop_names_no_law() -> None:
    """``ztt_env.loop`` (the closed loop, its layouts, the controller interface) names none
    of the project's laws: PID, SMC, the NDO, the hysteresis features, the residual."""
    bad = []
    for m, p in sorted(_modules().items()):
        if m == "ztt_env.loop" or m.startswith("ztt_env.loop."):
            bad += _law_words(p, p.relative_to(ROOT).as_posix())
    assert not bad, "\n".join(bad)


def test_the_law_word_check_sees_one(tmp_path: Path) -> None:
    """The checker itself: a name, a camelCase name, a comment, and the allowed exception."""
    f = tmp_path / "m.py"
    f.write_text("def simulate(residual):\n    return residual\n\n"
                 "def run(addedNdo):  # the PID's\n    window = 1\n    return window\n")
    assert _law_words(f, "ztt_env/loop/closed_loop.py") == [
        "ztt_env/loop/closed_loop.py:4 names 'ndo'", "ztt_env/loop/closed_loop.py:4 names 'pid'"]
