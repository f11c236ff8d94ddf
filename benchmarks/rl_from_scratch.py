"""RL from a zero residual, as a user's first experiment, beside the fitted linear residual.

Runs ``ztt train --algo sac --init zero --timesteps 100000 --val-every 25000``
(SAC over the shipped tuned SMC-NDO gains, every other option at ``ztt
train``'s default) into ``results/rl_from_scratch``, then draws its
validation score per checkpoint (1.0 = the base alone) beside the shipped
linear agent's validation score and half of its improvement, marking the
checkpoints the per-axis guard refuses. Prints the curve and writes
``results/rl_from_scratch/curve.png`` and ``curve.json``.

Run: ``python benchmarks/rl_from_scratch.py [STEPS] [--reuse]`` (default
100 000 steps; about 12 min on 2 cores; ``--reuse`` draws an earlier run in
``results/rl_from_scratch`` without training). Asserts nothing.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from agents.linear.agent import LINEAR_FILE  # noqa: E402
from ztt.cli import main as ztt  # noqa: E402

OUT = Path("results") / "rl_from_scratch"
SHIPPED = Path(__file__).resolve().parents[1] / "agents" / "data" / "default" / LINEAR_FILE


def main() -> None:
    """Train, read the validation record, print, draw and write."""
    args = [a for a in sys.argv[1:] if a != "--reuse"]
    steps = int(args[0]) if args else 100_000
    every = max(1, steps // 4)
    argv = ["train", "--algo", "sac", "--init", "zero", "--timesteps", str(steps),
            "--val-every", str(every), "--out", str(OUT), "--force"]
    print(f"ztt {' '.join(argv)}: SAC from a zero residual, {steps} steps, validated every "
          f"{every} (about {steps / 8000:.0f} min on 2 cores)", flush=True)
    t0 = time.perf_counter()
    if "--reuse" in sys.argv and (OUT / "validation.json").is_file():
        wall = float(json.loads((OUT / "agent.json").read_text())["record"]["wall_s"])
    else:
        code = ztt(argv)
        if code not in (0, 130):
            raise SystemExit(code)
        wall = time.perf_counter() - t0
    curve = json.loads((OUT / "validation.json").read_text())
    linear = json.loads(SHIPPED.read_text())["record"]["best"]["score"]
    half = 1.0 - (1.0 - linear) / 2
    print(f"{'steps':>8s} {'score':>7s}  admissible")
    for v in curve:
        print(f"{v['steps']:8d} {v['score']:7.4f}  {'yes' if v['admissible'] else 'no'}")
    print(f"the shipped linear agent: {linear:.4f}; half its improvement: {half:.4f}; "
          f"wall {wall:.0f} s")
    fig, ax = plt.subplots(figsize=(6.4, 3.4), constrained_layout=True)
    xs = [v["steps"] for v in curve]
    ax.plot(xs, [v["score"] for v in curve], "-", color="k", lw=1.5, label="SAC from zero")
    ok = [v for v in curve if v["admissible"]]
    bad = [v for v in curve if not v["admissible"]]
    ax.plot([v["steps"] for v in ok], [v["score"] for v in ok], "o", color="k",
            label="checkpoint (admissible)")
    ax.plot([v["steps"] for v in bad], [v["score"] for v in bad], "x", color="C3", ms=8,
            label="checkpoint (refused: an axis of a band above 1.02)")
    ax.axhline(1.0, color="0.5", ls="--", lw=1, label="the base alone")
    ax.axhline(linear, color="C0", lw=1.2, label=f"the shipped linear agent ({linear:.3f})")
    ax.axhline(half, color="C0", ls=":", lw=1.2, label=f"half its improvement ({half:.3f})")
    ax.set_xlabel("env steps")
    ax.set_ylabel("validation score (1.0 = base)")
    ax.set_title("SAC from a zero residual over the tuned SMC-NDO", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    fig.savefig(OUT / "curve.png", dpi=120)
    (OUT / "curve.json").write_text(json.dumps({"argv": ["ztt", *argv], "wall_s": wall,
                                                "linear_score": linear, "curve": curve},
                                               indent=1) + "\n")
    print(f"wrote {OUT / 'curve.png'} and {OUT / 'curve.json'}")


if __name__ == "__main__":
    main()
