"""Write the shipped tuned gains (``--gains default``) from a ``ztt tune`` gains.json.

``python benchmarks/ship_default_gains.py DIR/gains.json`` writes
``baselines/data/smc_ndo_tuned.json``: the SMC-NDO gains and a ``made_by``
record (the exact ``ztt tune`` command, the package version, the chosen
trial, the training and validation scores and sets). The study must be a
single-objective SMC-NDO study. ``tests/test_gains_file.py`` (slow) reruns
the recorded command and compares.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from baselines.gains_file import default_gains_path, read_gains_file
from ztt_env.files import write_json_atomic

#: The study metadata the shipped file keeps.
KEEP = ("command", "argv", "ztt_version", "controller", "sampler", "seed", "shared",
        "pruner", "cvar_alpha", "band_limit", "n_trials_requested", "chosen_trial", "scores",
        "training", "validation")


def shipped(path: Path) -> dict:
    """Return the shipped file's content built from ``ztt tune``'s gains.json at ``path``."""
    data = json.loads(path.read_text())
    study = data["study"]
    if study.get("controller") != "smc_ndo" or study.get("multi_objective"):
        raise SystemExit(f"{path}: not a single-objective smc_ndo study")
    if "command" not in study:
        raise SystemExit(f"{path}: no recorded command (written by an older ztt tune)")
    name, gains = read_gains_file(path, "smc_ndo")
    return {"gains": {name: data["gains"][name]},
            "made_by": {k: study[k] for k in KEEP if k in study}}


def main() -> None:
    """Write the file."""
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    out = write_json_atomic(default_gains_path(), shipped(Path(sys.argv[1])))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
