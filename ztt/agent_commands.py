"""``ztt train``: residual RL agents from the command line.

``ztt train`` fits a bounded residual law on top of a baseline (by default
the linear residual law over SMC-NDO with the shipped tuned gains, in the
compiled loop, no torch) on random training curves, and with ``--algo
sac|td3|ppo`` goes on with an SB3 learner (the ``rl`` extra), keeping the
checkpoint that scores best on the validation curves (docs/model.md §7). An agent is
judged on the test references by ``ztt scoreboard --agent DIR`` (or its alias
``ztt eval --agent DIR``, the agent beside its base controller).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path
from typing import Any

from baselines.gains_file import DEFAULT_GAINS, read_gains_file
from baselines.linear_kernels import MAX_LOOKAHEAD
from ztt.args import UsageError, choice_arg, in_flag, in_flags, int_arg, not_allowed
from ztt_env import StageParams
from ztt_env.console import log_stderr
from ztt_env.protocol import MAX_SEED
from ztt_env.references import SHAPE_OPTIONS, make_reference

__all__ = ["add_parsers", "DEFAULT_ALGO", "FLAGS", "RL_ONLY", "REFERENCE_OPTION_KEYS"]

#: ``ztt train``'s learner when ``--algo`` is not given.
DEFAULT_ALGO = "linear"
#: ``--gains`` value for the paper's Table 2 gains.
PAPER = "paper"
#: Wall time of the linear fit per second of training curve per step [s / s], one core.
LINEAR_FIT_S_PER_CURVE_S = 0.5
#: ``--quick``: training curves of the fit, and env steps of an SB3 learner.
QUICK_CURVES, QUICK_TIMESTEPS = 6, 2048
#: ``AgentConfig`` field -> the flag of ``ztt train`` that sets it (the words of its errors).
FLAGS: dict[str, str] = {
    "algo": "--algo", "base": "--base", "gains": "--gains", "gains_file": "--gains",
    "timesteps": "--timesteps", "n_envs": "--n-envs", "seed": "--seed",
    "residual_scale": "--residual-scale", "features": "--features", "init": "--init",
    "curves": "--curves", "reference_options": "--reference-options",
    "control_decimation": "--control-decimation", "val_every": "--val-every",
    "lookahead": "--lookahead", "hysteresis": "--hysteresis", "base_law": "--base-law",
    "plant": "--plant",
}
#: ``--hysteresis`` values -> ``AgentConfig.hysteresis``.
HYSTERESIS_CHOICES: dict[str, bool] = {"on": True, "off": False}
#: The words of a config's ``"unknown <what> 'x'; allowed: ..."`` -> the flag.
_WHAT = {"algorithm": "--algo", "base controller": "--base"}
#: Flags only the SB3 learners read (their ``args`` attribute -> the flag): the linear
#: fit has no RL stage (``timesteps``, ``val_every``, ``--resume``), steps no batch of
#: envs (``n_envs``), fits every observation entry (``features``) and starts from no
#: actor (``init``).
RL_ONLY: dict[str, str] = {
    "timesteps": "--timesteps", "n_envs": "--n-envs", "features": "--features",
    "init": "--init", "val_every": "--val-every", "resume": "--resume",
    "base_law": "--base-law",
}
#: Keys ``--reference-options`` takes: the ``random`` shape's options and its amplitude.
#: ``seed``, ``dt`` and ``duration`` are the protocol's (the split's seeds, the plant's
#: sample period, the episode's duration).
REFERENCE_OPTION_KEYS: tuple[str, ...] = ("amplitude", *sorted(SHAPE_OPTIONS["random"]))

# The agents package is imported inside the functions below, when a subcommand is
# built or run: agents.rl pulls torch and stable-baselines3 (the rl extra) as it trains
# or loads an SB3 agent, and `ztt --help` and `ztt bench` on the core install must not
# depend on what its modules import.


def _resumed(out: Path, given: dict[str, Any]) -> Any:
    """Return the config to resume the SB3 run in ``out`` with (``resumed_config``)."""
    from agents.rl.runs import resumed_config  # a run to resume is an SB3 one: the rl extra

    return resumed_config(out, given)


def _scale(text: str) -> tuple[float, ...]:
    rule = "1 or 3 comma-separated finite numbers >= 0 [effort units]"
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed: {rule}") from None
    if len(vals) not in (1, 3) or not all(math.isfinite(v) and v >= 0 for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed: {rule}")
    return vals


def _reference_options(text: str) -> dict[str, Any]:
    """Parse and check ``--reference-options`` (a JSON object of ``random``-curve options)."""
    flag, keys = "--reference-options", ", ".join(REFERENCE_OPTION_KEYS)
    try:
        opts = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{flag}: {text!r} is not JSON ({exc}); allowed: a JSON object of "
                         f"{keys}, e.g. '{{\"max_freq\": 4.0}}'") from None
    if not isinstance(opts, dict):
        raise UsageError(not_allowed(flag, text, f"a JSON object of {keys}, e.g. "
                                     "'{\"max_freq\": 4.0}'"))
    bad = [k for k in opts if k not in REFERENCE_OPTION_KEYS]
    if bad:
        raise UsageError(f"{flag}: key {bad[0]!r} is not allowed; allowed keys: {keys}")
    with in_flag(flag, keep_what=True):  # the values, as make_reference checks them
        make_reference("random", seed=0, duration=0.1, **opts)
    return opts


def _check_rl_only(args: argparse.Namespace) -> None:
    """Refuse the flags only an SB3 learner reads (:data:`RL_ONLY`) for the linear fit."""
    given = [flag for attr, flag in RL_ONLY.items() if getattr(args, attr) not in (None, False)]
    if given:
        algo = "--algo linear" if args.algo is not None else f"--algo {DEFAULT_ALGO} (the default)"
        raise UsageError(f"{given[0]} applies to --algo sac|td3|ppo, not to {algo}: the "
                         "linear fit has no RL stage; drop it or choose an SB3 learner")


def _base_law(spec: str) -> dict[str, Any]:
    """Read ``--base-law DIR|default``: the law of a linear agent's ``linear.json``."""
    from agents.config import law_from_record  # the linear agent: no torch
    from agents.linear.agent import LINEAR_FILE
    from agents.store import default_agent_path

    d = default_agent_path() if spec == "default" else Path(spec)
    path = d / LINEAR_FILE
    if not path.is_file():
        raise UsageError(f"--base-law: no linear agent in {spec!r} (no {LINEAR_FILE}); give "
                         "the directory of a `ztt train --algo linear` agent or 'default'")
    try:
        law = dict(json.loads(path.read_text())["law"])
        law_from_record(law)
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"--base-law: {path} holds no valid linear law ({exc})") from exc
    return law


def _lookahead(text: str) -> tuple[int, int]:
    """Parse ``--lookahead N,SPACING``: N in 1..MAX_LOOKAHEAD samples, SPACING >= 1 steps."""
    parts = text.split(",")
    try:
        n, spacing = (int(x) for x in parts)
    except ValueError:
        n = spacing = 0
    if len(parts) != 2 or not (1 <= n <= MAX_LOOKAHEAD) or spacing < 1:
        raise UsageError(not_allowed("--lookahead", text, f"N,SPACING with N in "
                                     f"1..{MAX_LOOKAHEAD} and SPACING >= 1 (agent steps)"))
    return n, spacing


def _cmd_train(args: argparse.Namespace) -> int:
    from agents.config import AgentConfig  # no torch

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {args.out!r} exists and is not a directory")
    if args.resume and args.force:
        raise UsageError("--resume and --force conflict: --force starts a new run in --out")
    if (args.algo or DEFAULT_ALGO) == "linear" and not (args.algo is None and args.resume):
        _check_rl_only(args)
    # the options given explicitly (None: not given)
    kw = {k: v for k, v in (("algo", args.algo), ("base", args.base), ("n_envs", args.n_envs),
                            ("seed", args.seed), ("features", args.features),
                            ("init", args.init), ("curves", args.curves),
                            ("timesteps", args.timesteps),
                            ("residual_scale", args.residual_scale),
                            ("control_decimation", args.control_decimation),
                            ("val_every", args.val_every)) if v is not None}
    if args.lookahead is not None:
        kw["lookahead"] = args.lookahead
    if args.base_law is not None:
        if args.gains is not None:
            raise UsageError("--gains conflicts with --base-law: the law's base keeps the "
                             "gains it was fitted over; drop one of them")
        law = _base_law(args.base_law)
        if args.base is not None and args.base != law["base"]:
            raise UsageError(f"--base {args.base} conflicts with --base-law {args.base_law}, "
                             f"a law over {law['base']}: drop --base")
        kw.update(base_law=law, base=law["base"], gains=law["gains"])
    if args.hysteresis is not None:
        if args.resume or (args.algo or DEFAULT_ALGO) != "linear":
            raise UsageError("--hysteresis applies to --algo linear (a new fit), not to "
                             f"{'--resume' if args.resume else '--algo ' + args.algo}: drop "
                             "it or choose the linear agent")
        kw["hysteresis"] = HYSTERESIS_CHOICES[args.hysteresis]
    gains_spec = args.gains
    if gains_spec is None and not args.resume and args.base_law is None:  # the shipped tuned
        # gains over SMC-NDO
        gains_spec = DEFAULT_GAINS if (args.base or AgentConfig().base) == "smc_ndo" else PAPER
    if gains_spec and gains_spec != PAPER:
        base = args.base
        if base is None:
            base = (_resumed(out, {}).base if args.resume and (out / "run.json").is_file()
                    else AgentConfig().base)
        with in_flag("--gains"):
            kw["gains"] = read_gains_file(gains_spec, base)[1].to_dict()
        kw["gains_file"] = gains_spec
    if args.reference_options:
        kw["reference_options"] = _reference_options(args.reference_options)
    if args.plant is not None:
        if args.resume:
            raise UsageError("--plant applies to a new run, not to --resume (the run keeps "
                             "the plant it started on)")
        with in_flag("--plant"):
            kw["plant"] = StageParams.from_file(args.plant).to_dict()
    if args.resume:
        if not (out / "run.json").is_file():
            raise UsageError(f"--resume: no run in {args.out!r} (no run.json)")
        with in_flags(FLAGS, _WHAT):
            cfg = _resumed(out, kw)
    else:
        with in_flags(FLAGS, _WHAT):
            cfg = AgentConfig(**{"algo": DEFAULT_ALGO, **kw})
    if args.quick:
        cfg = _quick(cfg, args)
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


def linear_fit_estimate(n_curves: int, iters: int, episode_duration: float) -> str:
    """Return the time a linear fit may take, in words (one core, from measured rates).

    A Gauss-Newton step runs every curve once per weight and line-search
    fraction: about :data:`LINEAR_FIT_S_PER_CURVE_S` s per second of curve. The
    fit stops at the first step that does not lower the error, so the total
    is an upper bound; the steps taken are often far fewer.
    """
    step_s = n_curves * (episode_duration + 0.7) * LINEAR_FIT_S_PER_CURVE_S
    total_s = (iters + 1) * step_s
    up_to = f"{total_s / 60:.0f} min" if total_s >= 90 else f"{total_s:.0f} s"
    return (f"about {step_s:.0f} s per step on one core, up to {up_to} in all (it stops at "
            "the first step that does not lower the error, often after a few)")


def _quick(cfg: Any, args: argparse.Namespace) -> Any:
    """``--quick``: a smoke run of ``cfg`` (few curves, one Gauss-Newton step, short RL)."""
    if args.resume:
        raise UsageError("--quick conflicts with --resume: a resumed run keeps its options")
    changes: dict[str, Any] = {
        "hyper": {**cfg.hyper, "init_curves": QUICK_CURVES, "init_iters": 1},
        "val_curves": 1}
    if cfg.algo != "linear":
        steps = args.timesteps or QUICK_TIMESTEPS
        changes.update(timesteps=steps, val_every=args.val_every or steps)
    return cfg.replace(**changes)


def _train_linear(cfg: Any, args: argparse.Namespace) -> int:
    """``ztt train --algo linear``: the fitted linear residual law alone (no RL, no torch)."""
    from agents.hyper import fit_budget  # the linear agent: no torch
    from agents.linear.agent import LINEAR_FILE
    from agents.linear.train import train_linear
    from agents.train_dir import clear_train_outputs

    out = Path(args.out)
    if args.resume:
        raise UsageError("--resume applies to --algo sac|td3|ppo: a linear agent has no RL "
                         "stage to continue; run again with --force")
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise UsageError(f"--out: {args.out!r} is not empty; pass --force to overwrite")
    if args.force:  # no file of an earlier agent (an SB3 one's model.zip, ...) stays
        for p in clear_train_outputs(out):
            log_stderr(f"--force: removed {p}")
    n, iters = fit_budget(cfg)
    log_stderr(f"ztt train --algo linear: fits a linear residual law over {cfg.base} on {n} "
               f"training curves in up to {iters + 1} Gauss-Newton steps, then validates it; "
               + linear_fit_estimate(n, iters, cfg.episode_duration))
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
    p.add_argument("--algo", type=choice_arg(ALGOS), default=None,
                   help=f"learner: {', '.join(ALGOS)} (default {DEFAULT_ALGO}: the linear "
                        "residual law fitted in the compiled loop, no RL; the others train "
                        "an SB3 learner after that fit)")
    p.add_argument("--base", type=choice_arg(BASES), default=None,
                   help=f"base controller: {', '.join(BASES)} (default {d.base})")
    p.add_argument("--gains", default=None, metavar="FILE|default|paper",
                   help="the base's gains: a JSON gains file (ztt tune / ztt bench --gains "
                        "format), 'default' (the shipped tuned SMC-NDO gains) or 'paper' (the "
                        "paper's Table 2); default: 'default' over smc_ndo, 'paper' otherwise")
    p.add_argument("--lookahead", type=_lookahead, default=None, metavar="N,SPACING",
                   help=f"reference lookahead in the observation: N samples (1-{MAX_LOOKAHEAD}) "
                        "SPACING agent steps apart (default: 8,10 for the linear agent, 1-8 "
                        "ms ahead at 10 kHz; 5,100 for an SB3 learner, 10-50 ms ahead)")
    p.add_argument("--timesteps", type=int_arg(lo=1), default=None,
                   help=f"env steps to train, summed over the envs (default {d.timesteps}; "
                        "SB3 learners only)")
    p.add_argument("--n-envs", type=int_arg(lo=1), default=None,
                   help=f"plants stepped together (default {d.n_envs}; SB3 learners only)")
    p.add_argument("--seed", type=int_arg(0, MAX_SEED), default=None,
                   help=f"seed (default {d.seed})")
    p.add_argument("--plant", default=None, metavar="PLANT.json",
                   help="the nominal plant (a --plant file, e.g. a `ztt identify` twin): the "
                        "training plants are drawn around it and validation runs on it; "
                        "default the paper's stage")
    p.add_argument("--residual-scale", type=_scale, default=None,
                   help="effort of a full action, 1 or 3 values [effort units]; default: "
                        "the env's default for the base (a tenth of its cancelling effort); "
                        f"with --algo linear or --init lstsq {BOUND_FACTOR:g} x the cancelling "
                        "effort")
    p.add_argument("--base-law", default=None, metavar="DIR|default",
                   help="start an SB3 learner on top of a linear agent's law: the law of "
                        "DIR/linear.json ('default': the shipped agent) becomes the base, so "
                        "the policy is that law plus a zero-initialised residual, and "
                        "validation scores it against that law (SB3 learners only)")
    p.add_argument("--hysteresis", type=choice_arg(tuple(HYSTERESIS_CHOICES)), default=None,
                   help="on, off: whether the linear law also weighs the nominal "
                        "inverse-hysteresis feed-forward of the reference, split into its high- "
                        f"and low-passed parts (default {'on' if d.hysteresis else 'off'}; "
                        "linear agent only)")
    p.add_argument("--features", type=choice_arg(FEATURES), default=None,
                   help=f"what the policy sees: {', '.join(FEATURES)} (default {d.features}: "
                        "the whole observation; reference: the reference lookahead and the "
                        "previous action only; SB3 learners only)")
    p.add_argument("--init", type=choice_arg(INITS), default=None,
                   help=f"the actor before RL: {', '.join(INITS)} (default {d.init}: a "
                        "linear policy fitted by least squares on training curves, in the "
                        "loop with --features all; zero: the base alone; SB3 learners only)")
    p.add_argument("--curves", type=choice_arg(CURVES), default=None,
                   help=f"curves of the least-squares fit, the RL episodes and validation: "
                        f"{', '.join(CURVES)} (default {d.curves}: a curve in each speed band "
                        "of ztt_env.protocol.SPEED_BANDS and in the rest-to-rest moves of "
                        "MOVES_BAND in turn; bands: the speed bands only; single: all drawn "
                        "with --reference-options)")
    p.add_argument("--reference-options", default=None,
                   help="JSON options of the random training curves, e.g. "
                        "'{\"max_freq\": 4.0}'; keys: " + ", ".join(REFERENCE_OPTION_KEYS)
                        + " (see ztt_env.references.make_reference)")
    p.add_argument("--control-decimation", type=int_arg(lo=1), default=None,
                   help="plant samples (0.1 ms each) per agent step (default "
                        f"{d.control_decimation}: the agent acts every sample, at the plant's "
                        "10 kHz; 10: at 1 kHz, the env's default); the lookahead keeps its "
                        "spacing in plant time (1-8 ms ahead for the linear agent, 10-50 ms "
                        "for an SB3 learner)")
    p.add_argument("--val-every", type=int_arg(lo=1), default=None,
                   help=f"env steps between validations (default {d.val_every}; SB3 learners "
                        "only)")
    p.add_argument("--out", default="results/agent", help="output directory")
    p.add_argument("--quick", action="store_true",
                   help=f"a smoke run: {QUICK_CURVES} training curves, one Gauss-Newton step, "
                        f"one validation curve per group; an SB3 learner {QUICK_TIMESTEPS} "
                        "steps unless --timesteps is given (numbers not comparable)")
    p.add_argument("--force", action="store_true",
                   help="train into a non-empty --out: first remove the files ztt train wrote "
                        "there (an earlier agent of either kind; other files are kept)")
    p.add_argument("--resume", action="store_true",
                   help="continue from --out's checkpoint with its run's options (only a "
                        "larger --timesteps may be given; another option that differs is an "
                        "error; SB3 learners only)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (SB3 learners only: the linear fit prints lines)")
    p.set_defaults(func=_cmd_train)
