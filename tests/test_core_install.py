"""`make bench` installs only the core: what runs there, and the one line of a missing extra.

Each row of :data:`ztt.extras.NEEDS` (the table of docs/cli.md) runs here as
one command in a core-only install: a row of the core runs to its end, a row
of an extra gives one ``ztt: error:`` line naming the extra and the command
that installs it, exit 2, and writes nothing.

The core-only install is the interpreter of ``ZTT_CORE_PYTHON`` if set (a venv
with ``pip install -e .`` only, which ``.ci/run`` builds); otherwise this
interpreter with every optional package made unimportable by a meta-path
finder (the same imports fail as in a core venv).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ztt.extras import EXTRAS, INSTALL, NEEDS

ROOT = Path(__file__).resolve().parents[1]
CORE_PYTHON = os.environ.get("ZTT_CORE_PYTHON")

# a meta-path finder that makes every optional package unimportable, as on a core install
BLOCK = """
import sys
class _Block:
    names = ("optuna", "torch", "stable_baselines3", "cmaes", "sqlalchemy", "psycopg",
             "pgserver", "tensorboard", "pytest")
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.names:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked: core install)",
                                      name=name)
        return None
sys.meta_path.insert(0, _Block())
from ztt.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _ztt(*args, cwd):
    if CORE_PYTHON:
        cmd = [CORE_PYTHON, "-m", "ztt.cli", *args]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout's code in the core venv
    else:
        cmd, env = [sys.executable, "-c", BLOCK, *args], None
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=900, env=env)


def test_the_core_install_really_lacks_the_extras(tmp_path):
    code = ("import importlib.util, json; print(json.dumps([m for m in %r "
            "if importlib.util.find_spec(m) is not None]))" % [m for ms in EXTRAS.values()
                                                               for m in ms])
    if CORE_PYTHON:
        r = subprocess.run([CORE_PYTHON, "-c", code], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout) == []
    else:
        pytest.skip("ZTT_CORE_PYTHON not set (.ci/run sets it): the extras are blocked "
                    "by a meta-path finder instead of absent")


def test_cli_parser_and_help_need_no_extra(tmp_path):
    for cmd in (["--help"], ["bench", "--help"], ["tune", "--help"], ["train", "--help"],
                ["scoreboard", "--help"]):
        r = _ztt(*cmd, cwd=tmp_path)
        assert r.returncode == 0, (cmd, r.stderr[-2000:])
        assert "usage:" in r.stdout


def _sb3_agent_dir(tmp_path: Path) -> str:
    d = tmp_path / "sb3_agent"
    d.mkdir()
    (d / "agent.json").write_text("{}")
    (d / "model.zip").write_bytes(b"")
    return str(d)


def _quick_bench(out):
    return ["bench", "--quick", "--experiments", "tracking", "--references", "star",
            "--controllers", "pid", "--no-figures", "--out", str(out)]


def _quick_scoreboard(out, *extra):
    return ["scoreboard", "--quick", "--references", "logo", "--speeds", "50", "--nominal-only",
            "--no-figures", "--no-progress", *extra, "--out", str(out)]


#: one command per row of ztt.extras.NEEDS: (its arguments given tmp dir and out dir, file
#: the run must write into out, or None: a row of an extra, which fails in one line)
CASES = {
    "`ztt info`, `ztt bench`, `ztt sysid`, `ztt calibrate`":
        (lambda tmp, out: _quick_bench(out), "benchmark.json"),
    "`ztt scoreboard`, `ztt compare`":
        (lambda tmp, out: _quick_scoreboard(out, "--entries", "smc_ndo,tuned"), "scoreboard.json"),
    "`ztt train` (`--algo linear`, the default)":
        (lambda tmp, out: ["train", "--quick", "--out", str(out)], "linear.json"),
    "`--agent DIR` with a linear agent (`ztt bench`, `scoreboard`, `eval`)":
        (lambda tmp, out: _quick_scoreboard(out, "--entries", "agent", "--agent", "default"),
         "scoreboard.json"),
    "`ztt identify`, `ztt simulate`, `ztt plan`":
        (lambda tmp, out: ["plan", "--reference", "spiral", "--speed", "50", "--no-figures",
                           "--out", str(out)], "plan.json"),
    "`ztt tune`": (lambda tmp, out: ["tune", "smc_ndo", "--n-trials", "1", "--out", str(out)],
                 None),
    "`ztt train --algo sac|td3|ppo`":
        (lambda tmp, out: ["train", "--algo", "ppo", "--quick", "--out", str(out)], None),
    "`--agent DIR` with an SB3 agent (`ztt bench`, `scoreboard`, `eval`)":
        (lambda tmp, out: [*_quick_bench(out), "--agent", _sb3_agent_dir(tmp)], None),
}


def test_every_row_of_the_table_has_a_case():
    rows = {c for c, extra, _ in NEEDS if extra != "tensorboard"}  # optional: test below
    assert set(CASES) == rows


@pytest.mark.parametrize("row", list(CASES))
def test_each_row_in_a_core_install(row, tmp_path):
    make_args, writes = CASES[row]
    extra = next(e for c, e, _ in NEEDS if c == row)
    out = tmp_path / "out"
    r = _ztt(*make_args(tmp_path, out), cwd=tmp_path)
    if extra is None:
        assert r.returncode == 0, r.stderr[-3000:]
        assert (out / writes).is_file()
        assert "Traceback" not in r.stderr
        return
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr[-3000:]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("ztt: error: ") and f"'{extra}' extra" in lines[0]
    assert INSTALL[extra] in lines[0]
    assert not out.exists()  # nothing written for a command that cannot run


def test_tensorboard_is_optional():
    """Without the tensorboard extra an SB3 run keeps no TensorBoard logs and nothing fails."""
    pytest.importorskip("stable_baselines3")
    code = ("import sys\n"
            "class B:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'tensorboard':\n"
            "            raise ModuleNotFoundError(name, name=name)\n"
            "sys.meta_path.insert(0, B())\n"
            "from pathlib import Path\n"
            "from agents.rl.runs import tensorboard_dir\n"
            "print(tensorboard_dir(Path('x')))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == "None", r.stderr


def test_quick_scoreboard_runs_on_the_core_install(tmp_path):
    """The default entries: the baselines run; the shipped agent is linear: no torch."""
    r = _ztt(*_quick_scoreboard(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    # the shipped agent is a linear law of the compiled loop: it runs without torch
    assert "agent: skipped" not in r.stderr and "smc_ndo+linear" in r.stderr
    assert "| smc_ndo |" in r.stdout and "| smc_ndo+linear |" in r.stdout
