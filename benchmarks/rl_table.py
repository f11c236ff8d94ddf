"""The RL benchmark table: each Zoo algorithm on ZTTStage-v2, a few seeds, one budget.

For each algorithm with a shipped hyperparameter file (``agents/data/zoo``: sac,
td3, ppo, tqc, crossq, ppo_lstm) and each seed, runs the RL Zoo's own command

    python -m rl_zoo3.train --algo ALGO --env ZTTStage-v2 --gym-packages ztt_env
        --conf-file agents/data/zoo/ALGO.yml -n STEPS --seed SEED
        -f OUT/runs/ALGO-sSEED --eval-freq -1 --num-threads 1 --device cpu
        -params callback:"[CheckpointCallback every EVERY steps, with normalisation]"

(the file's hyperparameters, only the budget and the checkpoints set here), then
scores every checkpoint and the final model on the validation curves ``ztt
train`` chooses on (:class:`agents.validation.Validator` of the shipped linear
agent's config: random curves of the validation split in the six speed bands
and rest-to-rest moves, four each, never a test shape), with the per-axis guard
(an axis above 1.02 of the base's on any band refuses a checkpoint):

- over the tuned base: the mean over bands, curves and axes of the true-pose
  RMSE over that of SMC-NDO with the shipped tuned gains alone (1.0 = the base);
- over the shipped linear law: the same over the shipped linear agent's RMSE
  on the same curves (1.0 = the law; below 1 beats it).

Per run the kept checkpoint is the best admissible one on validation, or the
base alone (1.0) if none is admissible, as ``ztt train`` keeps its agent. The
table gives per algorithm the mean and spread over seeds of the last
checkpoint's score and of the kept one's, the admissible runs, the wall time
and env steps per second. The best kept checkpoint of all runs (if none is
admissible: the lowest-scoring one, refused) goes on the scoreboard (the test
protocol, docs/scoreboard.md) beside its base and the shipped linear agent,
via ``policy_entry`` (``--scoreboard quick``: a smoke run of it, numbers not
comparable; ``none``: skipped). Nothing is chosen on the test shapes.

Writes ``OUT/rl_table.json`` (every checkpoint's scores, the commands, the
wall times), ``OUT/rl_table.md`` (the table), ``OUT/rl_table.png`` (validation
score against env steps, a line per run) and ``OUT/scoreboard/``.

Run: ``python benchmarks/rl_table.py [ALGO ...] [--steps N] [--seeds 0,1,2]
[--every N] [--out DIR] [--jobs N] [--reuse] [--scoreboard full|quick|none]`` (default
every algorithm, 200 000 steps, seeds 0, 1, 2, a checkpoint every 25 000, into
``results/rl_table``; SAC runs at about 100-300 env steps/s on one core, so the
default takes many hours; ``--reuse`` takes the runs already in OUT without
training them again, and their scores from ``rl_table.json`` when they are of
the same model files, and trains and scores only what is missing). Asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

from agents.rl.zoo import ENV_ID, ZOO_ALGOS, hyperparams_path, load_zoo_policy  # noqa: E402
from agents.rollout import simulate_agent_batch  # noqa: E402
from agents.store import load_agent  # noqa: E402
from agents.validation import LIMIT, NOISE_SEED, Validator, refusal  # noqa: E402
from baselines import make_controller  # noqa: E402
from ztt_env.console import log_stderr  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = Path("results") / "rl_table"
CHECKPOINT = "rl_model"


def zoo_command(algo: str, seed: int, steps: int, every: int, out: Path) -> list[str]:
    """The ``rl_zoo3.train`` command of one run (checkpoints with their normalisation)."""
    n_envs = int(yaml.safe_load(hyperparams_path(algo).read_text())[ENV_ID].get("n_envs", 1))
    log = out / "runs" / f"{algo}-s{seed}"
    run = log / algo / f"{ENV_ID}_1"
    cb = ("[{'stable_baselines3.common.callbacks.CheckpointCallback': dict("
          f"save_freq={max(1, every // n_envs)}, save_path={str(run)!r}, "
          f"name_prefix={CHECKPOINT!r}, save_vecnormalize=True)}}]")
    return [sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", ENV_ID,
            "--gym-packages", "ztt_env", "--conf-file",
            str(hyperparams_path(algo).relative_to(ROOT)), "-n", str(steps), "--seed",
            str(seed), "-f", str(log), "--eval-freq", "-1", "--num-threads", "1",
            "--device", "cpu", "--verbose", "0", "-params", f"callback:{cb}"]


def run_dir(out: Path, algo: str, seed: int) -> Path:
    """The Zoo's folder of one run."""
    return out / "runs" / f"{algo}-s{seed}" / algo / f"{ENV_ID}_1"


def train(algo: str, seed: int, steps: int, every: int, out: Path, reuse: bool,
          earlier: dict[str, Any]) -> tuple[str, float]:
    """Run the Zoo (or, with ``reuse``, take its earlier run); return the command and wall s."""
    cmd = zoo_command(algo, seed, steps, every, out)
    line = " ".join(shlex.quote(a) for a in ["python", *cmd[1:]])
    run = run_dir(out, algo, seed)
    key = f"{algo}-s{seed}"
    wall_file = out / "runs" / f"{key}.wall_s"
    if reuse and (run / f"{ENV_ID}.zip").is_file():
        if wall_file.is_file():
            return line, float(wall_file.read_text())
        return line, float(earlier.get(key, {}).get("wall_s", _files_wall(run)))
    if run.exists():
        raise SystemExit(f"{run} exists: remove it, or give --reuse")
    log = out / "runs" / f"{key}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    t0 = time.perf_counter()
    with open(log, "w") as f:
        r = subprocess.run(cmd, cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT,
                           check=False)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{key}: the Zoo exited with {r.returncode}; see {log}")
    wall_file.write_text(f"{wall:.3f}\n")
    return line, wall


def _files_wall(run: Path) -> float:
    """A run's training time from its files: the monitor's start to the saved model [s].

    For a run whose measured wall time was not kept; it leaves out the Zoo's
    start-up (imports, env creation), a few seconds.
    """
    try:
        head = (run / "0.monitor.csv").read_text().splitlines()[0]
        t0 = json.loads(head.lstrip("#"))["t_start"]
        return (run / f"{ENV_ID}.zip").stat().st_mtime - float(t0)
    except (OSError, IndexError, KeyError, ValueError):
        return math.nan


def checkpoints(run: Path, steps: int) -> list[tuple[int, Path]]:
    """The run's models by env steps: every checkpoint, then the final model."""
    out = []
    for p in run.glob(f"{CHECKPOINT}_*_steps.zip"):
        m = re.fullmatch(rf"{CHECKPOINT}_(\d+)_steps", p.stem)
        if m:
            out.append((int(m.group(1)), p))
    out.sort()
    final = run / f"{ENV_ID}.zip"
    if not out or out[-1][0] < steps:
        out.append((steps, final))  # the learner's last steps may pass the budget
    return out


def score_run(run: Path, steps: int, validator: Validator,
              linear_rmse: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """Every checkpoint's validation scores over the tuned base and over the linear law."""
    curve = []
    for n, path in checkpoints(run, steps):
        policy = load_zoo_policy(path)
        kw = policy.entry_kwargs()
        base = make_controller(kw["base_controller"], kw["gains"]).pack()
        if not np.array_equal(base, validator.cfg.controller().pack()):
            raise SystemExit(f"{path}: trained over another base than the tuned SMC-NDO")
        batch = validator.policy_batch(policy, kw["env_kwargs"])
        v = validator.scores_of(batch)
        lin = validator.scores_of(batch, base=linear_rmse)
        curve.append({"steps": n, "model": str(path), "score": v["score"],
                      "over_linear": lin["score"], "admissible": v["admissible"],
                      "axes": v["axes"], "bands": {g: v[g] for g in validator.groups},
                      "refused": "" if v["admissible"] else refusal(v)})
    return curve


def earlier_curve(record: dict[str, Any] | None, run: Path, steps: int
                  ) -> list[dict[str, Any]] | None:
    """An earlier run's scores from ``rl_table.json`` if they are of the same models, else None.

    Same models: the same checkpoint files, none newer than the record, and the
    same budget.
    """
    if not record or record.get("steps") != steps:
        return None
    models = [str(p) for _, p in checkpoints(run, steps)]
    curve = record["curve"]
    if [v["model"] for v in curve] != models:
        return None
    written = (run.parents[3] / "rl_table.json").stat().st_mtime
    return curve if all(Path(m).stat().st_mtime <= written for m in models) else None


def kept(curve: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The best admissible checkpoint (lowest score), or None."""
    ok = [v for v in curve if v["admissible"]]
    return min(ok, key=lambda v: v["score"]) if ok else None


def _ms(xs: list[float]) -> str:
    xs = [x for x in xs if math.isfinite(x)]
    if not xs:
        return "-"
    if len(xs) == 1:
        return f"{xs[0]:.3f}"
    return f"{np.mean(xs):.3f} ± {np.std(xs, ddof=1):.3f}"


def table(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    """The Markdown table of the runs, one line per algorithm."""
    head = ("| algorithm | seeds | env steps | last: over base | last: over linear law "
            "| kept: over base | kept: over linear law | admissible runs | wall s per run "
            "| env steps/s |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n")
    lines = []
    for algo in meta["algos"]:
        rs = [r for r in rows if r["algo"] == algo]
        if not rs:
            continue
        last = [r["curve"][-1] for r in rs]
        kp = [r["kept"] for r in rs]
        kept_base = [k["score"] if k else 1.0 for k in kp]
        kept_lin = [k["over_linear"] if k else meta["base_over_linear"] for k in kp]
        walls = [r["wall_s"] for r in rs if math.isfinite(r["wall_s"])]
        rate = [r["steps"] / w for r, w in ((r, r["wall_s"]) for r in rs)
                if math.isfinite(w) and w > 0]
        wall_s = f"{np.mean(walls):.0f}" if walls else "-"
        rate_s = f"{np.mean(rate):.0f}" if rate else "-"
        lines.append(
            f"| {algo} | {', '.join(str(r['seed']) for r in rs)} | {meta['steps']} "
            f"| {_ms([v['score'] for v in last])} | {_ms([v['over_linear'] for v in last])} "
            f"| {_ms(kept_base)} | {_ms(kept_lin)} | {sum(k is not None for k in kp)}/{len(rs)} "
            f"| {wall_s} | {rate_s} |")
    refs = (f"| the tuned base (SMC-NDO, shipped gains) | - | - | 1.000 | "
            f"{meta['base_over_linear']:.3f} | 1.000 | {meta['base_over_linear']:.3f} | - | - "
            f"| - |\n| the shipped linear law | - | - | {meta['linear_score']:.3f} | 1.000 "
            f"| {meta['linear_score']:.3f} | 1.000 | - | - | - |\n")
    return head + "\n".join(lines) + "\n" + refs


def draw(rows: list[dict[str, Any]], meta: dict[str, Any], path: Path) -> None:
    """Validation score (over the tuned base) against env steps: a line per run."""
    fig, ax = plt.subplots(figsize=(9.0, 4.4), constrained_layout=True)
    for i, algo in enumerate(meta["algos"]):
        for j, r in enumerate(r for r in rows if r["algo"] == algo):
            xs = [v["steps"] for v in r["curve"]]
            ax.plot(xs, [v["score"] for v in r["curve"]], "-", color=f"C{i}", lw=1.2,
                    alpha=0.85, label=algo if j == 0 else None)
            for v in r["curve"]:
                ax.plot(v["steps"], v["score"], "o" if v["admissible"] else "x",
                        color=f"C{i}", ms=4 if v["admissible"] else 7, mew=1.6)
    ax.axhline(1.0, color="0.4", ls="--", lw=1, label="the tuned base alone (1.0)")
    ax.axhline(meta["linear_score"], color="k", lw=1.6,
               label=f"the shipped linear law ({meta['linear_score']:.3f})")
    ax.plot([], [], "o", color="0.3", ms=4, label="checkpoint (admissible)")
    ax.plot([], [], "x", color="0.3", ms=7, mew=1.6,
            label=f"checkpoint (refused: an axis above {LIMIT})")
    finite = [v["score"] for r in rows for v in r["curve"] if math.isfinite(v["score"])]
    ax.set_yscale("log")  # ratios: 2.0 as far above the base as 0.5 below it
    ax.set_ylim(min(finite + [meta["linear_score"]]) / 1.05, max(finite + [1.0]) * 1.1)
    ax.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax.yaxis.set_minor_formatter(matplotlib.ticker.ScalarFormatter())
    ax.set_xlabel("env steps")
    ax.set_ylabel("validation score over the tuned base (log; lower is better)")
    ax.set_title(f"RL Zoo on {ENV_ID}: {meta['steps']} steps, seed(s) "
                 f"{', '.join(map(str, meta['seeds']))}", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def best_checkpoint(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The checkpoint that goes on the scoreboard: the best admissible of every run's.

    If no run has an admissible checkpoint (every kept agent is then its base
    alone), the lowest-scoring checkpoint of all, refused as it is, so that
    the scoreboard shows what the best RL policy does on the test shapes.
    """
    ok = [{**r["kept"], "algo": r["algo"], "seed": r["seed"]} for r in rows if r["kept"]]
    if not ok:
        ok = [{**v, "algo": r["algo"], "seed": r["seed"]} for r in rows for v in r["curve"]
              if math.isfinite(v["score"])]
    return min(ok, key=lambda v: v["score"])


def scoreboard(best: dict[str, Any], mode: str, out: Path) -> dict[str, Any]:
    """Put ``best`` (:func:`best_checkpoint`) on the scoreboard beside its base and the law."""
    from ztt.scoreboard import (
        ScoreboardConfig,
        agent_entries,
        base_entries,
        policy_entry,
        run_and_report,
    )

    policy = load_zoo_policy(best["model"])
    name = f"zoo-{best['algo']}-s{best['seed']}@{best['steps']}"
    mine = policy_entry(policy, name=name, **policy.entry_kwargs())
    entries = base_entries([mine]) + [mine]
    entries += agent_entries(["default"], taken=[e.name for e in entries])
    cfg = ScoreboardConfig(entries=entries, quick=mode == "quick", ilc_process=False)
    run_and_report(cfg, out / "scoreboard")
    data = json.loads((out / "scoreboard" / "scoreboard.json").read_text())
    return {"entry": mine.name, "model": best["model"], "admissible": best["admissible"],
            "validation_score": best["score"], "quick": mode == "quick",
            "scores": data["scores"]}


def main() -> None:
    """Train (or reuse) every run, score it on validation, write the table and figure."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("algos", nargs="*", metavar="ALGO",
                   help=f"algorithms (default all: {', '.join(ZOO_ALGOS)})")
    p.add_argument("--steps", type=int, default=200_000, help="env steps per run (200000)")
    p.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (0,1,2)")
    p.add_argument("--every", type=int, default=None,
                   help="env steps between checkpoints (default an eighth of --steps)")
    p.add_argument("--out", type=Path, default=OUT, help=f"output directory ({OUT})")
    p.add_argument("--jobs", type=int, default=1,
                   help="runs trained at once, each in its own Zoo process (1); each run's "
                        "wall time is then shared with the others'")
    p.add_argument("--reuse", action="store_true",
                   help="score the runs already in --out without training them again")
    p.add_argument("--scoreboard", choices=("full", "quick", "none"), default="full",
                   help="put the best kept run on the scoreboard: the test protocol, a "
                        "smoke run of it, or not (full)")
    args = p.parse_args()
    algos = args.algos or list(ZOO_ALGOS)
    bad = [a for a in algos if a not in ZOO_ALGOS]
    if bad:
        p.error(f"unknown algorithm {bad[0]!r}; allowed: {', '.join(ZOO_ALGOS)}")
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        p.error(f"--seeds {args.seeds!r}: comma-separated integers")
    if args.jobs < 1:
        p.error(f"--jobs {args.jobs}: must be at least 1")
    every = args.every or max(1, args.steps // 8)
    out: Path = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    print(f"{len(algos)} algorithms x {len(seeds)} seeds, {args.steps} env steps each, a "
          f"checkpoint every {every}, into {out}; each run scored on the validation curves "
          f"(roughly {args.steps / 150 / 60:.0f} min per off-policy run on one core)",
          flush=True)
    linear = load_agent("default")
    validator = Validator(linear.config)
    refs = validator.references()
    lin_batch = simulate_agent_batch(linear, refs, None, [NOISE_SEED] * len(refs))
    linear_rmse = validator.by_group(lin_batch.rmse_true)
    linear_score = validator.scores_of(lin_batch)["score"]
    base_rmse = np.concatenate([validator.base[g] for g in validator.groups])
    base_over_linear = validator.scores_of(dataclasses.replace(lin_batch, rmse_true=base_rmse),
                                           base=linear_rmse)["score"]
    earlier = {}
    if (out / "rl_table.json").is_file():
        earlier = {f"{r['algo']}-s{r['seed']}": r
                   for r in json.loads((out / "rl_table.json").read_text())["runs"]}
    meta = {"algos": algos, "seeds": seeds, "steps": args.steps, "every": every,
            "linear_score": linear_score, "base_over_linear": base_over_linear,
            "argv": ["python", "benchmarks/rl_table.py", *sys.argv[1:]]}
    md = ""
    rows: list[dict[str, Any]] = []
    runs = [(algo, seed) for algo in algos for seed in seeds]
    log_stderr(f"training {len(runs)} runs, {args.jobs} at a time")
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = {pool.submit(train, algo, seed, args.steps, every, out, args.reuse,
                               earlier): (algo, seed) for algo, seed in runs}
        for k, fut in enumerate(as_completed(futures), 1):
            algo, seed = futures[fut]
            line, wall = fut.result()
            log_stderr(f"[{k}/{len(runs)}] {algo} seed {seed}: trained in {wall:.0f} s; "
                       "scoring")
            curve = earlier_curve(earlier.get(f"{algo}-s{seed}"), run_dir(out, algo, seed),
                                  args.steps) if args.reuse else None
            if curve is None:
                curve = score_run(run_dir(out, algo, seed), args.steps, validator, linear_rmse)
            rows.append({"algo": algo, "seed": seed, "steps": args.steps, "command": line,
                         "wall_s": wall, "curve": curve, "kept": kept(curve)})
            rows.sort(key=lambda r: runs.index((r["algo"], r["seed"])))
            last = curve[-1]
            kp = kept(curve)
            print(f"{algo} seed {seed}: last {last['score']:.4f}"
                  f"{'' if last['admissible'] else ' x'} (over the linear law "
                  f"{last['over_linear']:.4f}); kept {kp['score'] if kp else 1.0:.4f}; "
                  f"wall {wall:.0f} s", flush=True)
            md = write(rows, meta, validator, linear.config, None, out)
    print(md)
    board = None
    if args.scoreboard != "none" and rows:
        board = scoreboard(best_checkpoint(rows), args.scoreboard, out)
    write(rows, meta, validator, linear.config, board, out)
    print(f"wrote {out / 'rl_table.md'}, {out / 'rl_table.json'} and {out / 'rl_table.png'}")


def write(rows: list[dict[str, Any]], meta: dict[str, Any], validator: Validator,
          cfg: Any, board: dict[str, Any] | None, out: Path) -> str:
    """Write the JSON, the table and the figure of the runs so far; return the table."""
    md = table(rows, meta)
    draw(rows, meta, out / "rl_table.png")
    (out / "rl_table.json").write_text(json.dumps(
        {**meta, "validation": {"groups": list(validator.groups),
                                "curves_per_group": cfg.val_curves,
                                "seed": cfg.seed, "limit": LIMIT},
         "runs": rows, "scoreboard": board}, indent=1) + "\n")
    cmd = " ".join(shlex.quote(a) for a in meta["argv"])
    done = len(rows) == len(meta["algos"]) * len(meta["seeds"])
    (out / "rl_table.md").write_text(
        f"# RL Zoo on {ENV_ID}\n\n`{cmd}`: {meta['steps']} env steps per run, seeds "
        f"{', '.join(map(str, meta['seeds']))}, a checkpoint every {meta['every']}"
        f"{'' if done else f' (INCOMPLETE: {len(rows)} of the runs so far)'}. Scores on "
        "the validation curves (1.0 = the tuned base alone; over the linear law: 1.0 = the "
        "shipped linear law); kept: the best admissible checkpoint of each run, the base "
        f"(1.0) if none.\n\n{md}")
    return md


if __name__ == "__main__":
    main()
