"""RL design choices from a zero residual: what each does to the validation score.

Trains ten residual agents over the shipped tuned SMC-NDO gains (or over
the shipped linear agent's law), each from a zero residual
(``init="zero"``), for 50 000 env steps, validated every 12 500, seed 0,
every other option at ``ztt train``'s default, each into
``results/rl_designs/<design>``:

- ``sac``: SAC with the defaults (gamma 0.95; at the default 10 kHz agent
  rate, ``control_decimation`` 1, a 1 / (1 - gamma) = 20-step = 2 ms horizon);
- ``sac_tau50ms``, ``sac_tau200ms``: SAC with gamma = exp(-dt / tau), dt the
  agent step, tau 50 ms and 200 ms;
- ``sac_lr1e-4``: SAC with learning rate 1e-4 (default 3e-4);
- ``sac_reference``: SAC whose actor sees the reference lookahead and its
  previous action only (``--features reference``; the critic sees all);
- ``sac_1khz``: SAC acting every 10 plant samples (``--control-decimation
  10``), each action held over 1 ms;
- ``sac_over_linear``, ``sac_mlp_over_linear``: SAC whose base is the shipped
  linear agent's law (``AgentConfig.base_law``), so that the policy starts
  at that law and adds a zero-initialised part, linear or an MLP of two
  layers of 64; their scores are relative to that law (the acceptance of
  "RL earns its place": 0.85 or below);
- ``td3``, ``ppo``: TD3 and PPO with the defaults.

``ztt train`` has no flag for a hyperparameter, so each run builds the
:class:`agents.config.AgentConfig` ``ztt train --algo ALGO --init zero
--timesteps 50000 --val-every 12500`` builds, with ``hyper`` holding the
override, and calls :func:`agents.rl.train.train` as the command does.
Prints a table (the score at each checkpoint, 1.0 = the base alone, ``x`` =
refused by the per-axis guard; the best admissible score; the wall time)
and writes ``results/rl_designs/curves.json`` and ``curves.png`` (score vs
env steps, one line per design, beside the base and the shipped linear
agent's validation score).

With the defaults SAC and TD3 take their first gradient step after
``learning_starts`` = 27 000 steps and hold the actor for ``critic_warmup``
= 2 000 updates (2 per 16 env steps): their actor moves from step 43 000 on
(the grey band of the figure); PPO's from its first rollout (4 096 steps),
and its last rollout ends past ``--steps`` (53 248 of 50 000).

Run: ``python benchmarks/rl_designs.py [DESIGN ...] [--steps N] [--every N]
[--out DIR] [--reuse]`` (default all designs, 50 000 steps validated every
12 500, into ``results/rl_designs``; 1-4 min per design on 2 cores, about
15 min in all; docs/agents.md draws ``--steps 150000 --every 25000 --out
results/rl_designs_150k``, about 30 min; ``--reuse`` draws the earlier runs
in ``--out`` without training, training only the designs that have none). Asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from agents.config import AgentConfig  # noqa: E402
from agents.hyper import default_hyper, with_default_hyper  # noqa: E402
from agents.linear.agent import LINEAR_FILE  # noqa: E402
from agents.rl.runs import RUN_FILE, VALIDATION_FILE  # noqa: E402
from agents.validation import LIMIT, refusal  # noqa: E402
from baselines.gains_file import DEFAULT_GAINS, read_gains_file  # noqa: E402
from ztt_env.console import log_stderr  # noqa: E402

OUT = Path("results") / "rl_designs"
SHIPPED = Path(__file__).resolve().parents[1] / "agents" / "data" / "default" / LINEAR_FILE
#: The plant's sample period [s].
PLANT_DT = 1e-4
#: The agent step at ``ztt train``'s default ``control_decimation`` [s].
AGENT_DT = AgentConfig().control_decimation * PLANT_DT
#: SAC's default discount.
GAMMA = default_hyper("sac", AgentConfig().n_envs)["gamma"]


def _gamma(tau: float) -> float:
    """Discount whose horizon is ``tau`` seconds at the default agent rate."""
    return math.exp(-AGENT_DT / tau)


#: Design -> (what it changes, AgentConfig fields beside the common ones).
DESIGNS: dict[str, tuple[str, dict[str, Any]]] = {
    "sac": (f"SAC defaults (gamma {GAMMA:g}: {AGENT_DT / (1 - GAMMA) * 1e3:g} ms horizon)",
            {"algo": "sac"}),
    "sac_tau50ms": (f"gamma {_gamma(0.05):.6f} (50 ms horizon)",
                    {"algo": "sac", "hyper": {"gamma": _gamma(0.05)}}),
    "sac_tau200ms": (f"gamma {_gamma(0.2):.6f} (200 ms horizon)",
                     {"algo": "sac", "hyper": {"gamma": _gamma(0.2)}}),
    "sac_lr1e-4": ("learning rate 1e-4 (default 3e-4)",
                   {"algo": "sac", "hyper": {"learning_rate": 1e-4}}),
    "sac_reference": ("actor sees lookahead + last action",
                      {"algo": "sac", "features": "reference"}),
    "sac_1khz": ("agent at 1 kHz (control_decimation 10; gamma 0.95: 20 ms)",
                 {"algo": "sac", "control_decimation": 10}),
    "sac_over_linear": ("SAC on top of the shipped linear law (score vs that law)",
                        {"algo": "sac", "base_law": "shipped"}),
    "sac_mlp_over_linear": ("as above, MLP actor [64, 64], zero output layer",
                            {"algo": "sac", "base_law": "shipped",
                             "hyper": {"actor_net": [64, 64]}}),
    "td3": ("TD3 defaults", {"algo": "td3"}),
    "ppo": ("PPO defaults (lr 1e-4)", {"algo": "ppo"}),
}


def actor_frozen_steps() -> int:
    """Env steps before SAC's and TD3's actor takes its first step, at the defaults."""
    n = AgentConfig().n_envs
    h = default_hyper("sac", n)
    per_step = max(1, round(h["utd"] * n))  # gradient steps per step of the n envs
    return int(h["learning_starts"] + h["critic_warmup"] * n / per_step)


def design_config(name: str, steps: int, every: int) -> AgentConfig:
    """The config ``ztt train --algo ALGO --init zero --timesteps STEPS`` builds, changed."""
    gains = read_gains_file(DEFAULT_GAINS, "smc_ndo")[1].to_dict()
    fields = dict(DESIGNS[name][1])
    if fields.get("base_law") == "shipped":  # the shipped linear agent's law as the base
        fields["base_law"] = json.loads(SHIPPED.read_text())["law"]
    return AgentConfig(**{"base": "smc_ndo", "gains": gains, "gains_file": DEFAULT_GAINS,
                          "init": "zero", "timesteps": steps, "val_every": every, "seed": 0,
                          **fields})


def command(cfg: AgentConfig, out: Path) -> str:
    """The ``ztt train`` line of ``cfg`` (the hyperparameters, which it has no flag for, after)."""
    argv = ["ztt", "train", "--algo", cfg.algo, "--init", "zero", "--timesteps",
            str(cfg.timesteps), "--val-every", str(cfg.val_every), "--seed", str(cfg.seed),
            "--out", str(out)]
    if cfg.features != "all":
        argv += ["--features", cfg.features]
    if cfg.control_decimation != AgentConfig().control_decimation:
        argv += ["--control-decimation", str(cfg.control_decimation)]
    line = " ".join(shlex.quote(a) for a in argv)
    if cfg.base_law is not None:
        line += " --base-law default"
    return line + (f"  # hyper {json.dumps(cfg.hyper)}" if cfg.hyper else "")


def run_design(name: str, steps: int, every: int, out_dir: Path, reuse: bool,
               earlier: dict[str, Any]) -> dict[str, Any]:
    """Train one design (or, with ``reuse``, read its earlier run); return its record."""
    from agents.rl.train import train  # the rl extra (SB3, torch)

    out = out_dir / name
    cfg = design_config(name, steps, every)
    if reuse and (out / VALIDATION_FILE).is_file() and (out / RUN_FILE).is_file():
        run = json.loads((out / RUN_FILE).read_text())
        want = with_default_hyper(cfg).to_dict()
        # a field the earlier run's config predates counts as its default
        diff = sorted(k for k in want if run["config"].get(k, AgentConfig().to_dict()[k])
                      != want[k])
        if diff:
            print(f"{name}: the earlier run in {out} differs from the design in {diff}",
                  flush=True)
        # the time this script measured (env build and final check included), else the run's
        wall = float(earlier.get(name, {}).get("wall_s", run["wall_s"]))
        cmd = run["command"]
    else:
        cmd = command(cfg, out)
        print(f"{name}: {cmd}", flush=True)
        t0 = time.perf_counter()
        train(cfg, out, force=True, progress=False, log=log_stderr, command=cmd)
        wall = time.perf_counter() - t0
    curve = json.loads((out / VALIDATION_FILE).read_text())
    ok = [v for v in curve if v["admissible"]]
    best = min(ok, key=lambda v: v["score"]) if ok else None
    keys = ("steps", "stage", "score", "admissible", "harmed_axes", "axes", "diverged",
            "saturated_more", *curve[0]["axes"])
    return {"design": name, "changes": DESIGNS[name][0], "command": cmd, "wall_s": wall,
            "timesteps": steps,
            "best": None if best is None else {"steps": best["steps"], "score": best["score"]},
            "curve": [{k: v[k] for k in keys} | {"refused": "" if v["admissible"]
                                                 else refusal(v)} for v in curve]}


def _columns(curve: list[dict[str, Any]], every: int, steps: int) -> list[int]:
    """The table column of each checkpoint: its nominal validation point, else the last.

    Column ``k`` is ``k * every`` steps (the last, ``steps``); a checkpoint past
    ``steps`` whose point is taken (PPO's last rollout ends past ``steps``)
    goes in the column after the last.
    """
    n = steps // every + (steps % every > 0)
    cols: list[int] = []
    for v in curve:
        k = min(round(v["steps"] / every), n)
        cols.append(n + 1 if k in cols else k)
    return cols


def print_table(runs: list[dict[str, Any]], steps: int, every: int) -> None:
    """One line per design: the score at each checkpoint, the best admissible, the wall time."""
    n = steps // every + (steps % every > 0)
    cols = {r["design"]: _columns(r["curve"], every, steps) for r in runs}
    marks = [f"{min(i * every, steps) / 1000:g}k" for i in range(n + 1)]
    marks += ["past end"] * any(n + 1 in c for c in cols.values())
    print(f"\n{'design':14s} {'what it changes':39s} "
          + " ".join(f"{m:>8s}" for m in marks) + f" {'best adm.':>15s} {'wall s':>7s}")
    for r in runs:
        cells = [f"{'-':>8s}"] * len(marks)
        for v, k in zip(r["curve"], cols[r["design"]], strict=True):
            cells[k] = f"{v['score']:7.4f}{' ' if v['admissible'] else 'x'}"
        b = r["best"]
        best = "-" if b is None else f"{b['score']:.4f} @{b['steps'] / 1000:.1f}k"
        print(f"{r['design']:14s} {r['changes']:39s} " + " ".join(cells)
              + f" {best:>15s} {r['wall_s']:7.0f}")
    print("score: mean over the validation groups of the agent's true-pose RMSE over the "
          "base's (1.0 = the base alone; lower is better); x: refused by the guard; columns: "
          "the nominal validation steps (the exact ones below)")
    for r in runs:
        print(f"  {r['design']}: checkpoints at {', '.join(str(v['steps']) for v in r['curve'])}")
        for v in r["curve"]:
            if not v["admissible"]:
                print(f"    refused at {v['steps']}: {v['refused']} (limit {LIMIT})")


def draw(runs: list[dict[str, Any]], linear: float, steps: int, path: Path) -> None:
    """Score vs env steps, one line per design; refused checkpoints as x."""
    fig, ax = plt.subplots(figsize=(9.6, 4.4), constrained_layout=True)
    for i, r in enumerate(runs):
        c = f"C{i}"
        xs = [v["steps"] for v in r["curve"]]
        ax.plot(xs, [v["score"] for v in r["curve"]], "-", color=c, lw=1.4,
                label=f"{r['design']}: {r['changes']}")
        for v in r["curve"]:
            ax.plot(v["steps"], v["score"], "o" if v["admissible"] else "x", color=c,
                    ms=4 if v["admissible"] else 9, mew=2)
    frozen = actor_frozen_steps()
    ax.axvspan(0, min(frozen, steps), color="0.92", zorder=0,
               label=f"SAC, TD3: actor not yet trained (first {frozen} steps)")
    ax.axhline(1.0, color="0.4", ls="--", lw=1, label="the base alone (1.0)")
    ax.axhline(0.85, color="0.4", ls=":", lw=1, label="15 % below the base (0.85)")
    ax.axhline(linear, color="k", lw=1.6,
               label=f"the shipped linear agent over the tuned base ({linear:.3f})")
    ax.plot([], [], "o", color="0.3", ms=4, label="checkpoint (admissible)")
    ax.plot([], [], "x", color="0.3", ms=9, mew=2,
            label=f"checkpoint (refused: an axis above {LIMIT})")
    ax.set_xlabel("env steps (summed over the 16 plants)")
    ax.set_ylabel("validation score (1.0 = base; lower is better)")
    fig.suptitle(f"RL designs from a zero residual, {steps} steps, seed 0 (base: the tuned "
                 "SMC-NDO; for *_over_linear the shipped linear law)", fontsize=10)
    top = max(v["score"] for r in runs for v in r["curve"] if math.isfinite(v["score"]))
    ax.set_ylim(min(linear, 0.85) - 0.03, min(max(top, 1.0) + 0.03, 2.0))
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    """Train (or reuse) the designs, print the table, write the curves and the figure."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("designs", nargs="*", metavar="DESIGN",
                   help=f"designs to run (default all: {', '.join(DESIGNS)})")
    p.add_argument("--steps", type=int, default=50_000, help="env steps per design (50000)")
    p.add_argument("--every", type=int, default=None,
                   help="env steps between validations (default a quarter of --steps)")
    p.add_argument("--out", type=Path, default=OUT, help=f"output directory ({OUT})")
    p.add_argument("--reuse", action="store_true",
                   help="draw the earlier runs in --out without training (train the "
                        "designs that have none)")
    args = p.parse_args()
    names = args.designs or list(DESIGNS)
    bad = [n for n in names if n not in DESIGNS]
    if bad:
        p.error(f"unknown design {bad[0]!r}; allowed: {', '.join(DESIGNS)}")
    every = args.every or max(1, args.steps // 4)
    out: Path = args.out
    print(f"{len(names)} designs, {args.steps} steps each, validated every {every} "
          f"(agent step {AGENT_DT * 1e3:g} ms), into {out}", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    earlier = {}
    if (out / "curves.json").is_file():
        earlier = {r["design"]: r for r in json.loads((out / "curves.json").read_text())["designs"]}
    runs = [run_design(n, args.steps, every, out, args.reuse, earlier) for n in names]
    linear = json.loads(SHIPPED.read_text())["record"]["best"]["score"]
    print_table(runs, args.steps, every)
    print(f"the base alone: 1.0; the shipped linear agent: {linear:.4f}; 15 % below the base: "
          f"0.85; total wall {sum(r['wall_s'] for r in runs):.0f} s")
    draw(runs, linear, args.steps, out / "curves.png")
    (out / "curves.json").write_text(json.dumps(
        {"argv": sys.argv, "steps": args.steps, "val_every": every, "agent_dt_s": AGENT_DT,
         "linear_score": linear, "designs": runs}, indent=1) + "\n")
    print(f"wrote {out / 'curves.png'} and {out / 'curves.json'}")


if __name__ == "__main__":
    main()
