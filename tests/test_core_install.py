"""`make bench` installs only the core: the CLI and the benchmark must not need the extras."""

import subprocess
import sys

# a meta-path finder that makes every optional package unimportable, as on a core install
BLOCK = """
import sys
class _Block:
    names = ("optuna", "torch", "stable_baselines3", "cmaes", "sqlalchemy", "psycopg",
             "pgserver", "tensorboard", "pytest")
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.names:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked: core install)")
        return None
sys.meta_path.insert(0, _Block())
from ztt.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _ztt(*args, cwd):
    return subprocess.run([sys.executable, "-c", BLOCK, *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def test_cli_parser_and_help_need_no_extra(tmp_path):
    for cmd in (["--help"], ["bench", "--help"], ["tune", "--help"], ["train", "--help"],
                ["scoreboard", "--help"]):
        r = _ztt(*cmd, cwd=tmp_path)
        assert r.returncode == 0, (cmd, r.stderr[-2000:])
        assert "usage:" in r.stdout


def test_quick_bench_runs_on_the_core_install(tmp_path):
    r = _ztt("bench", "--quick", "--experiments", "tracking", "--references", "star",
             "--controllers", "pid", "--no-figures", "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "out" / "benchmark.json").is_file()


def test_quick_scoreboard_runs_on_the_core_install(tmp_path):
    """The default entries: the baselines run; the agent (rl extra) is skipped with a note."""
    r = _ztt("scoreboard", "--quick", "--references", "logo", "--speeds", "50", "--nominal-only",
             "--no-figures", "--no-progress", "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    # the shipped agent is a linear law of the compiled loop: it runs without torch
    assert "agent: skipped" not in r.stderr and "smc_ndo+linear" in r.stderr
    assert "| smc_ndo |" in r.stdout and "| smc_ndo+linear |" in r.stdout
