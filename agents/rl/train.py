"""Train a residual agent: progress, periodic validation, checkpoints, best model, resume.

Layout of the output directory ``out``:

- ``agent.json``, ``model.zip``: the best agent so far (lowest admissible
  validation score; the untrained agent, score 1.0, is the first, then with
  ``init="lstsq"`` the least-squares feed-forward it starts RL from, and, if
  validation refused the fit on some axes only, the fit with those axes'
  residuals off (stage ``"feedforward-masked"``)), loadable by
  :func:`agents.store.load_agent` and ``ztt eval --agent out``;
- ``checkpoint/``: the latest learner state (model, replay buffer, step count)
  for ``--resume``; written every validation and on Ctrl-C;
- ``validation.json``, ``validation.png``: the validation curve;
- ``tb/``: TensorBoard logs, when tensorboard is installed.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.config import AgentConfig
from agents.env_settings import resolve_settings
from agents.hyper import default_hyper, fit_budget
from agents.json_files import as_json, write_json
from agents.layout import env_layout
from agents.rl.agent import (
    AGENT_FILE,
    MODEL_FILE,
    ResidualAgent,
    agent_document,
    load_sb3_agent,
    save_agent,
)
from agents.rl.feedforward import FeedforwardFit, fit_feedforward, load_feedforward
from agents.rl.learners import (
    ACTOR_SQUASH,
    build_for_config,
    load_model,
    mask_cross_axis,
    set_torch_threads,
)
from agents.rl.training_env import make_training_env
from agents.rl.vec_env import native_env
from agents.rollout import simulate_agent
from agents.validation import AXIS_NAMES, Validator, axes_to_switch_off
from ztt_env.console import Progress, log_stderr

__all__ = ["train", "TrainResult", "resumed_config", "resume_seed"]

CHECKPOINT = "checkpoint"
RUN_FILE = "run.json"
#: Stage name of the fit validated with the axes it hurt switched off.
MASKED_STAGE = "feedforward-masked"


class TrainResult(dict):
    """The training record (a dict): ``validation`` history, ``best``, ``wall_s``, ..."""


def _check_out(out: Path, force: bool, resume: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} exists and is not a directory")
    if resume:
        if not (out / CHECKPOINT / MODEL_FILE).is_file():
            raise ValueError(f"--resume: no checkpoint in {str(out / CHECKPOINT)!r}")
        return
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise ValueError(f"--out {str(out)!r} is not empty; pass --force to overwrite or "
                             "--resume to continue")
        for name in (AGENT_FILE, MODEL_FILE, RUN_FILE, "validation.json", "validation.png"):
            (out / name).unlink(missing_ok=True)
        for name in (CHECKPOINT, "tb"):
            shutil.rmtree(out / name, ignore_errors=True)


def _saved_config(out: Path) -> tuple[AgentConfig, dict[str, Any]]:
    path = out / RUN_FILE
    try:
        prior = json.loads(path.read_text())
        return AgentConfig.from_dict(prior["config"]), prior
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"--resume: unreadable {str(path)!r} ({exc!r})") from None


def _as_json(cfg: AgentConfig) -> dict[str, Any]:
    """``cfg`` as it reads back from JSON (tuples as lists), for comparisons."""
    return as_json(cfg.to_dict())


def resumed_config(out: str | Path, given: dict[str, Any]) -> AgentConfig:
    """Return the config to resume the run in ``out`` with, given explicitly set options.

    Parameters
    ----------
    out : str or Path
        A training directory (with ``run.json``).
    given : dict
        :class:`AgentConfig` fields the user set explicitly. ``timesteps`` may
        extend the run (a smaller total than the run's keeps the run's); any
        other field must equal the run's.

    Returns
    -------
    AgentConfig
        The run's config, with the extended ``timesteps``.

    Raises
    ------
    ValueError
        One line naming the first option that differs from the run's.
    """
    saved, _ = _saved_config(Path(out))
    for key, value in given.items():
        if key == "timesteps":
            continue
        try:
            changed = _as_json(saved.replace(**{key: value}))[key] != _as_json(saved)[key]
        except ValueError:  # the value does not even combine with the run's other options
            changed = True
        if changed:
            raise ValueError(f"--resume: {key}={value!r} differs from the run in {str(out)!r} "
                             f"({key}={getattr(saved, key)!r}); drop the option to resume, or "
                             "start a new run with --force")
    steps = max(int(given.get("timesteps", saved.timesteps)), saved.timesteps)
    return saved.replace(timesteps=steps)


def resume_seed(seed: int, steps: int) -> int:
    """Seed of the training env streams when a run of ``seed`` resumes after ``steps`` steps.

    SB3 re-seeds a loaded learner's env with the run's own seed, which would
    replay the run's first episodes; a resumed run instead continues with
    streams derived from the seed and the step count (deterministic, distinct
    for every resume point). The result is below ``2**31 - 4097``, so that
    sub-env ``i`` (seeded ``result + i``) still gets a valid seed.
    """
    return int(np.random.SeedSequence([int(seed), int(steps)]).generate_state(1)[0]
               % (2**31 - 1 - 4096))


def _tensorboard_dir(out: Path) -> str | None:
    try:
        import tensorboard  # noqa: F401  # the optional tensorboard extra: is it installed?
    except ImportError:
        return None
    return str(out / "tb")


def _plot(history: list[dict[str, Any]], groups: list[str], path: Path) -> None:
    try:
        import matplotlib  # HEAVY: about 0.5 s to import; only this figure needs it

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    if not history:
        return
    steps = [h["steps"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for key, style in [*((g, "-o") for g in groups), ("score", "-k")]:
        ax.plot(steps, [h[key] for h in history], style, ms=3, label=key)
    ax.axhline(1.0, color="grey", lw=0.8, ls="--")
    values = [h[g] for h in history for g in [*groups, "score"] if h[g] > 0]
    if values and max(values) / min(values) > 10.0:
        ax.set_yscale("log")  # a checkpoint far off would flatten the others to a line
    ax.set_xlabel("env steps")
    ax.set_ylabel("true RMSE / base (validation)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train(cfg: AgentConfig | None, out: str | Path, *, force: bool = False, resume: bool = False,
          progress: bool = True, log: Callable[[str], None] = log_stderr,
          command: str | None = None) -> TrainResult:
    """Train the residual agent of ``cfg`` into ``out``.

    Parameters
    ----------
    cfg : AgentConfig or None
        With ``resume``: None (the run's config), or a config equal to the
        run's but for ``timesteps`` (a larger total extends the run; see
        :func:`resumed_config`); any other difference raises a ``ValueError``.
        The resumed env streams are seeded by :func:`resume_seed`.
    out : str or Path
        Output directory (see the module docstring).
    force : bool
        Overwrite a non-empty ``out``.
    resume : bool
        Continue from ``out/checkpoint``.
    progress : bool
        Show a tqdm bar.
    log : callable
        Receives one-line messages.
    command : str, optional
        The command line, recorded.

    Returns
    -------
    TrainResult
        The record written into ``agent.json``; ``interrupted`` is True after Ctrl-C.
    """
    out = Path(out)
    _check_out(out, force, resume)
    threads = set_torch_threads()
    prior: dict[str, Any] = {}
    if resume:
        saved, prior = _saved_config(out)
        if cfg is not None:
            merged = _as_json(cfg.replace(
                hyper={**default_hyper(cfg.algo, cfg.n_envs, cfg.init), **cfg.hyper}))
            run = _as_json(saved.replace(hyper={
                **default_hyper(saved.algo, saved.n_envs, saved.init), **saved.hyper}))
            for key in run:
                if key != "timesteps" and merged[key] != run[key]:
                    raise ValueError(f"--resume: {key}={getattr(cfg, key)!r} differs from the "
                                     f"run in {str(out)!r} ({key}={getattr(saved, key)!r})")
        steps = saved.timesteps if cfg is None else max(cfg.timesteps, saved.timesteps)
        cfg = saved.replace(timesteps=steps)
        settings = prior["env_settings"]
        fit = None
    elif cfg is None:
        raise ValueError("train: a config is needed unless resuming")
    else:
        cfg = cfg.replace(hyper={**default_hyper(cfg.algo, cfg.n_envs, cfg.init),
                                 **cfg.hyper})
        settings = resolve_settings(cfg)
        fit = _feedforward(cfg, settings, log)
    out.mkdir(parents=True, exist_ok=True)
    env = make_training_env(cfg, settings)
    lay = env_layout(native_env(env))
    run_doc = {"config": cfg.to_dict(), "env_settings": settings, "layout": lay,
               "command": command or prior.get("command"),
               "resumes": list(prior.get("resumes", [])),
               "feedforward": fit.to_dict() if fit is not None else prior.get("feedforward")}
    # keep the prior history (validation, best, wall time) until the next checkpoint
    write_json(out / RUN_FILE, {**prior, **run_doc})
    tb = _tensorboard_dir(out)
    if resume:
        model = load_model(cfg, lay, out / CHECKPOINT / MODEL_FILE, env=env,
                           tensorboard_log=tb)
        if cfg.hyper.get("per_axis") and not cfg.hyper.get("actor_net"):
            mask_cross_axis(model)
        buf = out / CHECKPOINT / "replay_buffer.pkl"
        if buf.is_file() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(buf)
        env_seed = resume_seed(cfg.seed, model.num_timesteps)
        model.set_random_seed(env_seed)  # SB3's load re-seeded the env with cfg.seed
        run_doc["resumes"].append({"steps": int(model.num_timesteps), "env_seed": env_seed})
        history: list[dict[str, Any]] = prior.get("validation", [])
        wall0 = float(prior.get("wall_s", 0.0))
        log(f"resuming at step {model.num_timesteps} of {cfg.timesteps}")
    else:
        model = build_for_config(cfg, env, lay, tensorboard_log=tb)
        history, wall0 = [], fit.wall_s if fit is not None else 0.0  # the fit is part of the run
    validator = Validator(cfg)
    t_start = time.perf_counter()
    state: dict[str, Any] = {"best": prior.get("best"), "note": "val -"}

    def record(interrupted: bool) -> TrainResult:
        return TrainResult(validation=history, best=state["best"],
                           wall_s=wall0 + time.perf_counter() - t_start,
                           steps=int(model.num_timesteps), torch_threads=threads,
                           interrupted=interrupted, command=run_doc["command"],
                           feedforward=run_doc["feedforward"])

    def checkpoint(interrupted: bool = False) -> None:
        ck = out / CHECKPOINT
        ck.mkdir(exist_ok=True)
        model.save(ck / "model.tmp.zip")
        (ck / "model.tmp.zip").replace(ck / MODEL_FILE)
        if hasattr(model, "save_replay_buffer"):
            model.save_replay_buffer(ck / "replay_buffer.pkl")
        rec = record(interrupted)
        write_json(out / RUN_FILE, {**run_doc, **rec})
        write_json(out / "validation.json", history)
        _plot(history, list(validator.groups), out / "validation.png")

    def validate(stage: str = "rl", **extra: Any) -> None:
        agent = ResidualAgent(model, cfg, settings, lay)
        s = validator.score(agent)
        entry = {"steps": int(model.num_timesteps), "stage": stage,
                 "wall_s": wall0 + time.perf_counter() - t_start, **extra, **s}
        history.append(entry)
        if getattr(model, "_logger", None) is not None:  # set once learn() has started
            for key in ("score", *validator.groups):
                model.logger.record(f"validation/{key}", s[key])
        best = state["best"]
        if s["admissible"] and math.isfinite(s["score"]) and (best is None
                                                            or s["score"] < best["score"]):
            state["best"] = entry
            save_agent(out, model, cfg, settings, lay, record(False))
        state["note"] = (f"val {s['score']:.3f} (best {state['best']['score']:.3f})"
                         if state["best"] else f"val {s['score']:.3f}")
        log(f"validation at {entry['steps']} steps ({stage}): {validator.describe(s)}")
        checkpoint()

    class _Loop(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            done = history[-1]["steps"] if history else -1
            self.next_val = done + cfg.val_every if done >= 0 else 0

        def _on_step(self) -> bool:
            bar.update(self.num_timesteps, state["note"])
            if self.num_timesteps >= self.next_val:
                validate()
                self.next_val = self.num_timesteps + cfg.val_every
            return True

    bar = Progress(cfg.timesteps, int(model.num_timesteps), unit="step", enabled=progress,
                   log=log)
    interrupted = False
    try:
        if not history:
            validate("untrained")  # the untrained agent: its base controller, score 1.0
        fitted = any(h.get("stage") == "feedforward" for h in history)
        if fit is None and run_doc["feedforward"] is not None:
            # resumed: interrupted before the fitted checkpoint, or before the masked one
            fit = FeedforwardFit.from_dict(run_doc["feedforward"])
        if fit is not None and not fitted:
            load_feedforward(model, fit, lay, cfg.features)
            validate("feedforward")
        off = _axes_to_mask(history)
        if fit is not None and off:
            names = ", ".join(AXIS_NAMES[a] for a in off)
            log(f"the fit hurts {names} on validation: validating it with the residual of "
                f"{names} off")
            load_feedforward(model, fit.without_axes(off), lay, cfg.features)
            validate(MASKED_STAGE, masked_axes=off)
        remaining = cfg.timesteps - int(model.num_timesteps)
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=_Loop(),
                        reset_num_timesteps=not resume, tb_log_name="run",
                        progress_bar=False)
        if history[-1]["steps"] != model.num_timesteps:
            validate()
    except KeyboardInterrupt:
        interrupted = True
        log(f"interrupted at step {model.num_timesteps}: checkpoint saved; continue with "
            "--resume")
    finally:
        bar.close()
    checkpoint(interrupted)
    rec = record(interrupted)
    if state["best"] is None:  # interrupted in the untrained agent's validation
        env.close()
        raise KeyboardInterrupt
    _finalise(out, cfg, settings, lay, rec, validator)
    env.close()
    return rec


def _axes_to_mask(history: list[dict[str, Any]]) -> list[int]:
    """Return the axes whose fitted residual to switch off ([]: none, or done already).

    When the fit's checkpoint is the latest and was refused only on some axes
    (:func:`agents.validation.axes_to_switch_off`), the fit is validated again
    with those axes' weights at zero: a second checkpoint, admissible if the
    other axes gain without them. RL then starts from it.
    """
    if not history or history[-1].get("stage") != "feedforward":
        return []
    return axes_to_switch_off(history[-1])


def _feedforward(cfg: AgentConfig, settings: dict[str, Any],
                 log: Callable[[str], None]) -> Any:
    """Fit the least-squares feed-forward of ``cfg`` (None unless ``cfg.init == "lstsq"``)."""
    if cfg.init != "lstsq":
        return None
    if cfg.hyper.get("actor_net"):
        raise ValueError(f"init 'lstsq' needs a linear actor (actor_net []), not actor_net "
                         f"{list(cfg.hyper['actor_net'])}; use init 'zero' (--init zero)")
    n_curves, iters = fit_budget(cfg)
    return fit_feedforward(cfg, scale=settings["residual_scale"], squash=ACTOR_SQUASH[cfg.algo],
                           n_curves=n_curves, iters=iters, log=log)


def _finalise(out: Path, cfg: AgentConfig, settings: dict[str, Any], lay: dict[str, Any],
              rec: TrainResult, validator: Any) -> None:
    """Record, in the best agent's ``agent.json``, the run and a check RMSE to reproduce."""
    agent = load_sb3_agent(out)
    group = next(iter(validator.groups))
    ref = validator.groups[group][0]
    r = simulate_agent(agent, ref, seed=0)
    rec["check"] = {"reference": "random", "split": "validation",
                    "reference_seed": validator.seeds[0], "group": group,
                    "reference_options": dict(validator.options[group]),
                    "duration_s": cfg.episode_duration, "noise_seed": 0,
                    "rmse_true": [float(x) * 1e6 for x in r.metrics.rmse_true],
                    "rmse_measured": [float(x) * 1e6 for x in r.metrics.rmse_measured],
                    "units": ["um", "urad", "urad"]}
    rec["best_record"] = agent.record.get("best")
    doc = agent_document(agent.config, agent.env_settings, agent.layout, dict(rec))
    write_json(out / AGENT_FILE, doc)
