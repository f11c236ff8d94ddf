"""``ztt train``: residual RL agents from the command line.

``ztt train`` learns a bounded residual on top of a baseline (SAC by default)
on random training curves and keeps the checkpoint that scores best on the
validation curves (docs/model.md §7); it needs the ``rl`` extra. An agent is
judged on the test references by ``ztt scoreboard --agent DIR`` (or its alias
``ztt eval --agent DIR``, the agent beside its base controller).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from baselines.gains_file import read_gains_file
from ztt_env.console import log_stderr

__all__ = ["add_parsers", "DEFAULT_ALGO"]

#: ``ztt train``'s learner when ``--algo`` is not given.
DEFAULT_ALGO = "linear"
#: Wall time of the linear fit per second of training curve per step [s / s], one core.
LINEAR_FIT_S_PER_CURVE_S = 0.5

# The agents package is imported inside the functions below, when a subcommand is
# built or run: agents.rl pulls torch and stable-baselines3 (the rl extra) as it trains
# or loads an SB3 agent, and `ztt --help` and `ztt bench` on the core install must not
# depend on what its modules import.


def _resumed(out: Path, given: dict[str, Any]) -> Any:
    """Return the config to resume the SB3 run in ``out`` with (``resumed_config``)."""
    from agents.rl.runs import resumed_config  # a run to resume is an SB3 one: the rl extra

    return resumed_config(out, given)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} must be >= 1")
    return v


def _scale(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give 1 or 3 comma-separated numbers "
                                         "[effort units]") from None
    if len(vals) not in (1, 3):
        raise argparse.ArgumentTypeError(f"{text!r}: give 1 or 3 comma-separated numbers")
    return vals


def _cmd_train(args: argparse.Namespace) -> int:
    from agents.config import ALGOS, BASES, AgentConfig  # no torch

    if args.timesteps is not None and args.timesteps < 1:
        raise ValueError(f"--timesteps {args.timesteps} must be >= 1")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {args.out!r} exists and is not a directory")
    if args.resume and args.force:
        raise ValueError("--resume and --force conflict: --force starts a new run in --out")
    if args.algo is not None and args.algo not in ALGOS:
        raise ValueError(f"unknown algorithm {args.algo!r}; allowed: {list(ALGOS)}")
    if args.base is not None and args.base not in BASES:
        raise ValueError(f"unknown base controller {args.base!r}; allowed: {list(BASES)}")
    # the options given explicitly (None: not given)
    kw = {k: v for k, v in (("algo", args.algo), ("base", args.base), ("n_envs", args.n_envs),
                            ("seed", args.seed), ("features", args.features),
                            ("init", args.init), ("curves", args.curves),
                            ("timesteps", args.timesteps),
                            ("residual_scale", args.residual_scale),
                            ("control_decimation", args.control_decimation),
                            ("val_every", args.val_every)) if v is not None}
    if args.gains:
        base = args.base
        if base is None:
            base = (_resumed(out, {}).base if args.resume and (out / "run.json").is_file()
                    else AgentConfig().base)
        kw["gains"] = read_gains_file(args.gains, base)[1].to_dict()
        kw["gains_file"] = args.gains
    if args.reference_options:
        try:
            opts = json.loads(args.reference_options)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--reference-options {args.reference_options!r} is not JSON: "
                             f"{exc}") from None
        if not isinstance(opts, dict):
            raise ValueError(f"--reference-options {args.reference_options!r} must be a JSON "
                             "object, e.g. '{\"max_freq\": 4.0}'")
        kw["reference_options"] = opts
    if args.resume:
        if not (out / "run.json").is_file():
            raise ValueError(f"--resume: no run in {args.out!r} (no run.json)")
        cfg = _resumed(out, kw)
    else:
        cfg = AgentConfig(**{"algo": DEFAULT_ALGO, **kw})
    if cfg.algo == "linear":
        return _train_linear(cfg, args)
    from agents.rl.train import train  # an SB3 learner: the rl extra (SB3, torch)

    try:
        rec = train(cfg, out, force=args.force, resume=args.resume,
                    progress=not args.no_progress, log=log_stderr,
                    command="ztt " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    except KeyboardInterrupt:
        log_stderr(f"ztt train: interrupted before the first checkpoint; nothing in "
                   f"{args.out!r} to resume: start again (with --force)")
        return 130
    best = rec["best"]
    print(f"trained {rec['steps']} steps in {rec['wall_s']:.0f} s; best validation score "
          f"{best['score']:.4f} at {best['steps']} steps (1.0 = the base alone); "
          f"agent in {out}/")
    return 130 if rec["interrupted"] else 0


def _train_linear(cfg: Any, args: argparse.Namespace) -> int:
    """``ztt train --algo linear``: the fitted linear residual law alone (no RL, no torch)."""
    from agents.hyper import fit_budget  # the linear agent: no torch
    from agents.linear.agent import LINEAR_FILE
    from agents.linear.train import train_linear

    out = Path(args.out)
    if args.resume:
        raise ValueError("--resume: a linear agent has no RL stage to continue; run again "
                         "with --force")
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise ValueError(f"--out {args.out!r} is not empty; pass --force to overwrite")
    n, iters = fit_budget(cfg)
    # measured: about 0.5 s of one core per second of curve per Gauss-Newton step
    minutes = n * (iters + 1) * (cfg.episode_duration + 0.7) * LINEAR_FIT_S_PER_CURVE_S / 60
    log_stderr(f"ztt train --algo linear: fits a linear residual law over {cfg.base} on {n} "
               f"training curves in up to {iters + 1} Gauss-Newton steps (about "
               f"{max(1, round(minutes))} min on one core), then validates it")
    rec = train_linear(cfg, out, log=log_stderr,
                       command="ztt " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    best = rec["best"]
    print(f"fitted in {rec['wall_s']:.0f} s; validation score {best['score']:.4f} "
          f"({best['stage']}; 1.0 = the base alone); agent in {out}/{LINEAR_FILE}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add the ``train`` subcommand to the ``ztt`` parser's ``sub``."""
    from agents.config import ALGOS, BASES, CURVES, FEATURES, INITS, AgentConfig  # no torch
    from agents.env_settings import BOUND_FACTOR

    d = AgentConfig()

    p = sub.add_parser("train", help="train a residual RL agent on top of a baseline")
    p.add_argument("--algo", default=None,
                   help=f"learner: {', '.join(ALGOS)} (default {DEFAULT_ALGO}: the linear "
                        "residual law fitted in the compiled loop, no RL; the others train "
                        "an SB3 learner after that fit)")
    p.add_argument("--base", default=None,
                   help=f"base controller: {', '.join(BASES)} (default {d.base})")
    p.add_argument("--gains", default=None, help="JSON gains file (ztt tune / ztt bench "
                   "--gains format); default the paper's Table 2")
    p.add_argument("--timesteps", type=int, default=None,
                   help=f"env steps to train, summed over the envs (default {d.timesteps})")
    p.add_argument("--n-envs", type=_positive_int, default=None,
                   help=f"plants stepped together (default {d.n_envs})")
    p.add_argument("--seed", type=int, default=None, help=f"seed (default {d.seed})")
    p.add_argument("--residual-scale", type=_scale, default=None,
                   help="effort of a full action, 1 or 3 values [effort units]; default: "
                        f"the env's default for the base, times {BOUND_FACTOR:g} with --init "
                        "lstsq")
    p.add_argument("--features", default=None,
                   help=f"what the policy sees: {', '.join(FEATURES)} (default {d.features}: "
                        "the whole observation; reference: the reference lookahead and the "
                        "previous action only)")
    p.add_argument("--init", default=None,
                   help=f"the actor before RL: {', '.join(INITS)} (default {d.init}: a "
                        "linear policy fitted by least squares on training curves, in the "
                        "loop with --features all; zero: the base alone)")
    p.add_argument("--curves", default=None,
                   help=f"curves of the least-squares fit, the RL episodes and validation: "
                        f"{', '.join(CURVES)} (default {d.curves}: a curve in each speed band "
                        "of ztt_env.protocol.SPEED_BANDS and in the rest-to-rest moves of "
                        "MOVES_BAND in turn; bands: the speed bands only; single: all drawn "
                        "with --reference-options)")
    p.add_argument("--reference-options", default=None,
                   help="JSON options of the random training curves, e.g. "
                        "'{\"max_freq\": 4.0}' (see ztt_env.references.make_reference)")
    p.add_argument("--control-decimation", type=_positive_int, default=None,
                   help="plant samples (0.1 ms each) per agent step (default "
                        f"{d.control_decimation}: the agent acts every sample, at the plant's "
                        "10 kHz; 10: at 1 kHz, the env's default); the lookahead stays "
                        "10-50 ms ahead")
    p.add_argument("--val-every", type=_positive_int, default=None,
                   help=f"env steps between validations (default {d.val_every})")
    p.add_argument("--out", default="results/agent", help="output directory")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    p.add_argument("--resume", action="store_true",
                   help="continue from --out's checkpoint with its run's options (only a "
                        "larger --timesteps may be given; another option that differs is an "
                        "error)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)
