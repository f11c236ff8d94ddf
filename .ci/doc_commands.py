r"""Run every command of README.md and examples/README.md as written, with .venv active.

Each fenced ``bash`` block is split into its commands (one a line, ``\``
continuations joined) and each command runs in ``bash`` from the repository
root, with ``.venv/bin`` first on ``PATH`` and ``VIRTUAL_ENV`` set, as after
the quick start's ``source .venv/bin/activate``; each fenced ``python`` block
runs as one script with ``.venv/bin/python``. A command whose text gives a
quick variant runs as that variant (:data:`QUICK`); a command that cannot run
here says why (:data:`SKIP`). Every key of both tables must still be in the
docs (a changed command fails here until the table follows). The time each
command took is printed beside the time the text gives (:data:`BUDGET_S`).

Usage: ``.venv/bin/python .ci/doc_commands.py [--list]`` (exit 1 if a command fails).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "examples" / "README.md"]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)

#: command as written -> the quick variant the text names (the full run is the user's)
QUICK = {
    "ztt bench": "ztt bench --quick",  # make bench above ran it in full
    "ztt tune smc_ndo --eval-processes 2 --out results/tune":
        "ztt tune smc_ndo --n-trials 20 --out results/tune",
    "ztt train --out results/agent": "ztt train --out results/agent --quick",
    "ztt scoreboard": "ztt scoreboard --quick",
    "ztt identify --design results/experiment.csv":
        "ztt identify --design results/experiment.csv --duration 15",
}
#: command (or a block's first line) -> why it does not run here
SKIP = {
    "make test": ".ci/run runs it first",
}
#: the time the text gives a command or block (by its first line) [s], printed beside
BUDGET_S = {
    "make bench": 300.0,  # "a few minutes" on a fresh machine, "about 30 s" later
    "import gymnasium as gym": 120.0,  # "about 2 min on two cores"
    "python examples/baseline_on_reference.py --quick --out results/examples": 10.0,
}


def commands(text: str) -> list[tuple[str, str]]:
    """Return the ``(kind, command)`` pairs of a Markdown text: bash lines, python blocks."""
    out: list[tuple[str, str]] = []
    for m in FENCE.finditer(text):
        kind, body = m.group(1), m.group(2)
        if kind == "python":
            out.append(("python", body))
        elif kind in ("bash", "sh"):
            body = body.replace("\\\n", " ")
            for line in body.splitlines():
                cmd = re.sub(r"\s+#.*$", "", line).strip()
                cmd = re.sub(r"\s+", " ", cmd)
                if cmd and not cmd.startswith("#"):
                    out.append(("bash", cmd))
    return out


def _key(kind: str, cmd: str) -> str:
    return cmd.strip().splitlines()[0].strip() if kind == "python" else cmd


def main(argv: list[str]) -> int:
    """Run (or with ``--list``, list) the docs' commands; return the exit code."""
    found = [(doc, kind, cmd) for doc in DOCS for kind, cmd in commands(doc.read_text())]
    keys = {_key(k, c) for _, k, c in found}
    stale = [k for k in (*QUICK, *SKIP, *BUDGET_S) if k not in keys]
    if stale:
        print(f"doc_commands: no longer in the docs (update the tables): {stale}")
        return 1
    env = dict(os.environ)
    venv = ROOT / ".venv"
    env["VIRTUAL_ENV"] = str(venv)
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env.pop("PYTHONHOME", None)
    failed: list[str] = []
    for doc, kind, cmd in found:
        key = _key(kind, cmd)
        where = doc.relative_to(ROOT)
        if key in SKIP:
            print(f"== {where}: {key}\n   skipped: {SKIP[key]}", flush=True)
            continue
        run = QUICK.get(key, cmd)
        print(f"== {where}: {key}" + (f"\n   as its quick variant: {run}" if run != cmd else ""),
              flush=True)
        if "--list" in argv:
            continue
        t0 = time.perf_counter()
        if kind == "python":
            with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
                f.write(cmd)
            r = subprocess.run([str(venv / "bin" / "python"), f.name], cwd=ROOT, env=env)
            os.unlink(f.name)
        else:
            r = subprocess.run(["bash", "-c", run], cwd=ROOT, env=env)
        dt = time.perf_counter() - t0
        budget = BUDGET_S.get(key)
        note = "" if budget is None else (f" (the text gives {budget:.0f} s"
                                          + ("; OVER IT)" if dt > budget else ")"))
        print(f"   exit {r.returncode} in {dt:.0f} s{note}", flush=True)
        if r.returncode != 0:
            failed.append(f"{where}: {key}")
    if failed:
        print("doc_commands: failed:\n  " + "\n  ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
