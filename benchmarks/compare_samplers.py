"""Sampler comparison on the default SMC-NDO objective (the table in docs/tuning.md).

For each sampler (TPE, GP, CMA-ES, random) and seed (0, 1, 2) a 200-trial
study runs on the default training set (``ztt tune`` defaults; the training
curves and plants are those of seed 0 for every run, so only the sampler's
seed varies), and the choice that ``ztt tune`` would make after 50, 100 and
200 trials (the best ``top_k`` training trials re-scored on the validation
set) is scored on validation. Writes a CSV, a JSON and the Markdown table
(``--out``, default ``results/compare_samplers``) and prints the table.

Run once: ``python benchmarks/compare_samplers.py`` (about 10 minutes here).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import optuna  # noqa: E402

from tuning.choice import choose  # noqa: E402
from tuning.objective import Objective  # noqa: E402
from tuning.samplers import SAMPLERS  # noqa: E402
from tuning.storage import open_storage  # noqa: E402
from tuning.study import TuneConfig, run_worker  # noqa: E402

warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
optuna.logging.set_verbosity(optuna.logging.WARNING)

CHECKPOINTS = (50, 100, 200)
SEEDS = (0, 1, 2)


def main() -> None:
    """Run the comparison and write the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/compare_samplers")
    ap.add_argument("--samplers", default=",".join(SAMPLERS))
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)),
                    help="sampler seeds (GP costs seconds per trial: fewer seeds for it)")
    args = ap.parse_args()
    seeds = [int(x) for x in args.seeds.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = TuneConfig(n_trials=max(CHECKPOINTS))
    train = Objective(base.space(), base.training_set())
    val = Objective(base.space(), base.validation_set())
    rows = []
    for name in args.samplers.split(","):
        for seed in seeds:
            # the sampler's seed varies; the training/validation sets stay seed 0's
            cfg = replace(base, sampler=name, seed=0)
            with tempfile.TemporaryDirectory() as tmp:
                h = open_storage(None, tmp)
                t0 = time.perf_counter()
                run_worker(cfg, h, "cmp", objective=train, sampler_seed=seed)
                wall = time.perf_counter() - t0
                study = optuna.load_study(study_name="cmp", storage=h.storage)
                row = {"sampler": name, "seed": seed, "wall_s": wall}
                for n in CHECKPOINTS:
                    c = choose(cfg, study, upto=n, objective=val)
                    row[f"val_{n}"] = c.validation_score
                    row[f"train_{n}"] = c.train_score
            rows.append(row)
            print(f"{name:7s} seed {seed}: " + "  ".join(
                f"{n}: {row[f'val_{n}']:.4f}" for n in CHECKPOINTS)
                + f"  ({wall:.0f} s)", flush=True)
    with open(out / "compare_samplers.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "compare_samplers.json").write_text(json.dumps(rows, indent=2) + "\n")
    lines = ["| sampler | " + " | ".join(f"validation after {n}" for n in CHECKPOINTS)
             + " | wall per 200 trials [s] |", "|---|" + "---:|" * (len(CHECKPOINTS) + 1)]
    for name in args.samplers.split(","):
        rs = [r for r in rows if r["sampler"] == name]
        cells = []
        for n in CHECKPOINTS:
            v = np.array([r[f"val_{n}"] for r in rs])
            cells.append(f"{v.mean():.3f} ± {v.std(ddof=1):.3f} ({v.min():.3f}–{v.max():.3f})"
                         if len(v) > 1 else f"{v[0]:.3f} (1 seed)")
        lines.append(f"| {name} | " + " | ".join(cells)
                     + f" | {np.mean([r['wall_s'] for r in rs]):.0f} |")
    table = "\n".join(lines) + "\n"
    (out / "compare_samplers.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
