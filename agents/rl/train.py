"""Train a residual agent: progress, periodic validation, checkpoints, best model, resume.

A run (:func:`train`) writes the directory of :mod:`agents.rl.runs`: the best
agent so far in ``agent.json`` and ``model.zip`` (lowest admissible
validation score; the untrained agent, score 1.0, is the first, then with
``init="lstsq"`` the least-squares feed-forward it starts RL from, and, if
validation refused the fit on some axes only, the fit with those axes'
residuals off (stage :data:`MASKED_STAGE`)), loadable by
:func:`agents.store.load_agent` and ``ztt eval --agent out``; a checkpoint
for ``--resume``, written every validation and on Ctrl-C; the validation
curve; TensorBoard logs when tensorboard is installed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypedDict

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from agents.config import AgentConfig
from agents.env_settings import resolve_settings
from agents.hyper import fit_budget, with_default_hyper
from agents.json_files import write_json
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
from agents.rl.figures import plot_validation
from agents.rl.learners import (
    ACTOR_SQUASH,
    build_for_config,
    load_model,
    mask_cross_axis,
    set_torch_threads,
)
from agents.rl.runs import (
    CHECKPOINT,
    REPLAY_BUFFER,
    RUN_FILE,
    VALIDATION_FIGURE,
    VALIDATION_FILE,
    config_fields,
    prepare_out,
    resume_config,
    resume_seed,
    saved_run,
    tensorboard_dir,
)
from agents.rl.shaping import ResidualShaping
from agents.rl.training_env import make_training_env
from agents.rl.vec_env import native_env
from agents.rollout import simulate_agent
from agents.validation import AXIS_NAMES, Validator, axes_to_switch_off
from ztt_env.console import Progress, log_stderr
from ztt_env.metrics import DISPLAY_SCALE, DISPLAY_UNITS

__all__ = ["train", "TrainRecord", "MASKED_STAGE"]

#: Stage name of the fit validated with the axes it hurt switched off.
MASKED_STAGE = "feedforward-masked"


class _Record(TypedDict):
    validation: list[dict[str, Any]]
    best: dict[str, Any] | None
    wall_s: float
    steps: int
    torch_threads: int
    interrupted: bool
    command: str | None
    feedforward: dict[str, Any] | None


class TrainRecord(_Record, total=False):
    """The record of a training run: a plain dict, as ``run.json`` and ``agent.json`` hold it.

    ``validation``: the validation entries (steps, stage, wall time and the
    scores of :meth:`agents.validation.Validator.score`), oldest first;
    ``best``: the entry of the agent kept (None before the first);
    ``wall_s``: the run's time, the fit's included [s]; ``steps``: env steps
    trained; ``torch_threads``; ``interrupted``: True after Ctrl-C;
    ``command``: the command line; ``feedforward``: the fit's record
    (:meth:`agents.rl.feedforward.FeedforwardFit.to_dict`) or None. Once the
    run ends, ``check`` (a validation run of the best agent, to reproduce:
    its reference and seeds, true and measured RMSE [µm, µrad]) and
    ``best_record`` (``best`` when the best agent was saved).
    """

    check: dict[str, Any]
    best_record: dict[str, Any] | None


class _Run:
    """One training run in ``out``: the learner, its validation history and the files.

    Parameters
    ----------
    out : Path
        The run's directory.
    cfg : AgentConfig
        The run's config (default hyperparameters filled in).
    settings : dict
        The env settings (:func:`agents.env_settings.resolve_settings`).
    lay : dict
        The env's observation layout.
    model : BaseAlgorithm
        The learner, built or loaded from the checkpoint.
    doc : dict
        What ``run.json`` holds beside the record (config, settings, layout,
        command, resumes, fit).
    history : list of dict
        The validation entries so far (a resumed run's).
    best : dict or None
        The entry of the best agent so far.
    wall0 : float
        Time already spent [s] (the fit, or the resumed run's).
    threads : int
        Torch's intra-op threads (recorded).
    progress : bool
        Show a progress bar.
    log : callable
        Receives one-line messages.
    """

    def __init__(self, out: Path, cfg: AgentConfig, settings: dict[str, Any],
                 lay: dict[str, Any], model: BaseAlgorithm, doc: dict[str, Any],
                 history: list[dict[str, Any]], best: dict[str, Any] | None, wall0: float,
                 threads: int, progress: bool, log: Callable[[str], None]) -> None:
        self.out, self.cfg, self.settings, self.lay, self.model = out, cfg, settings, lay, model
        self.doc, self.history, self.best = doc, history, best
        self.wall0, self.threads, self.log = wall0, threads, log
        self.validator = Validator(cfg)
        self.t_start = time.perf_counter()
        #: The latest validation score, beside the progress bar.
        self.note = "val -"
        self.bar = Progress(cfg.timesteps, int(model.num_timesteps), unit="step",
                            enabled=progress, log=log)

    def wall_s(self) -> float:
        """Return the run's time so far [s]."""
        return self.wall0 + time.perf_counter() - self.t_start

    def record(self, interrupted: bool) -> TrainRecord:
        """Return the training record now."""
        return TrainRecord(validation=self.history, best=self.best, wall_s=self.wall_s(),
                           steps=int(self.model.num_timesteps), torch_threads=self.threads,
                           interrupted=interrupted, command=self.doc["command"],
                           feedforward=self.doc["feedforward"])

    def checkpoint(self, interrupted: bool = False) -> None:
        """Write the learner's state, ``run.json`` and the validation curve."""
        ck = self.out / CHECKPOINT
        ck.mkdir(exist_ok=True)
        self.model.save(ck / "model.tmp.zip")
        (ck / "model.tmp.zip").replace(ck / MODEL_FILE)
        if hasattr(self.model, "save_replay_buffer"):
            self.model.save_replay_buffer(ck / REPLAY_BUFFER)
        write_json(self.out / RUN_FILE, {**self.doc, **self.record(interrupted)})
        write_json(self.out / VALIDATION_FILE, self.history)
        plot_validation(self.history, list(self.validator.groups), self.out / VALIDATION_FIGURE)

    def validate(self, stage: str = "rl", **extra: Any) -> None:
        """Score the learner on the validation curves; keep it if it is the best; checkpoint."""
        model, validator = self.model, self.validator
        s = validator.score(ResidualAgent(model, self.cfg, self.settings, self.lay))
        entry = {"steps": int(model.num_timesteps), "stage": stage, "wall_s": self.wall_s(),
                 **extra, **s}
        self.history.append(entry)
        if getattr(model, "_logger", None) is not None:  # set once learn() has started
            for key in ("score", *validator.groups):
                model.logger.record(f"validation/{key}", s[key])
        if s["admissible"] and math.isfinite(s["score"]) and (
                self.best is None or s["score"] < self.best["score"]):
            self.best = entry
            save_agent(self.out, model, self.cfg, self.settings, self.lay, self.record(False))
        self.note = (f"val {s['score']:.3f} (best {self.best['score']:.3f})" if self.best
                     else f"val {s['score']:.3f}")
        self.log(f"validation at {entry['steps']} steps ({stage}): {validator.describe(s)}")
        self.checkpoint()

    def start(self, fit: FeedforwardFit | None) -> None:
        """Validate what RL starts from: the untrained agent, the fit, the fit's kept axes.

        Each stage runs once: a resumed run does the ones it had not done.
        """
        if not self.history:
            self.validate("untrained")  # the untrained agent: its base controller, score 1.0
        if fit is None:
            return
        if not any(h.get("stage") == "feedforward" for h in self.history):
            load_feedforward(self.model, fit, self.lay, self.cfg.features)
            self.validate("feedforward")
        off = _axes_to_mask(self.history)
        if off:
            names = ", ".join(AXIS_NAMES[a] for a in off)
            self.log(f"the fit hurts {names} on validation: validating it with the residual "
                     f"of {names} off")
            load_feedforward(self.model, fit.without_axes(off), self.lay, self.cfg.features)
            self.validate(MASKED_STAGE, masked_axes=off)

    def learn(self, resume: bool) -> None:
        """Train to ``cfg.timesteps``, validating every ``cfg.val_every`` steps and at the end."""
        remaining = self.cfg.timesteps - int(self.model.num_timesteps)
        if remaining > 0:
            self.model.learn(total_timesteps=remaining, callback=_Validation(self),
                             reset_num_timesteps=not resume, tb_log_name="run",
                             progress_bar=False)
        if self.history[-1]["steps"] != self.model.num_timesteps:
            self.validate()


class _Validation(BaseCallback):
    """SB3 callback: the run's progress bar every step, a validation every ``val_every``."""

    def __init__(self, training: _Run) -> None:
        super().__init__()
        self.training = training
        done = training.history[-1]["steps"] if training.history else -1
        self.next_val = done + training.cfg.val_every if done >= 0 else 0

    def _on_step(self) -> bool:
        run = self.training
        run.bar.update(self.num_timesteps, run.note)
        if self.num_timesteps >= self.next_val:
            run.validate()
            self.next_val = self.num_timesteps + run.cfg.val_every
        return True


def train(cfg: AgentConfig | None, out: str | Path, *, force: bool = False, resume: bool = False,
          progress: bool = True, log: Callable[[str], None] = log_stderr,
          command: str | None = None) -> TrainRecord:
    """Train the residual agent of ``cfg`` into ``out``.

    Parameters
    ----------
    cfg : AgentConfig or None
        With ``resume``: None (the run's config), or a config equal to the
        run's but for ``timesteps`` (a larger total extends the run; the rule
        of :func:`agents.rl.runs.resume_config`); any other difference raises
        a ``ValueError``. The resumed env streams are seeded by
        :func:`agents.rl.runs.resume_seed`.
    out : str or Path
        Output directory (see the module docstring).
    force : bool
        Overwrite a non-empty ``out``.
    resume : bool
        Continue from ``out/checkpoint``.
    progress : bool
        Show a progress bar.
    log : callable
        Receives one-line messages.
    command : str, optional
        The command line, recorded.

    Returns
    -------
    TrainRecord
        The record written into ``agent.json``; ``interrupted`` is True after Ctrl-C.

    Raises
    ------
    KeyboardInterrupt
        On Ctrl-C before the first agent was saved (nothing to resume from).
    """
    out = Path(out)
    prepare_out(out, force, resume)
    threads = set_torch_threads()
    prior: dict[str, Any] = {}
    if resume:
        saved, prior = saved_run(out)
        cfg = resume_config(saved, {} if cfg is None else config_fields(cfg), out)
        settings = prior["env_settings"]
        fit = None
    elif cfg is None:
        raise ValueError("train: a config is needed unless resuming")
    else:
        cfg = with_default_hyper(cfg)
        settings = resolve_settings(cfg)
        fit = _feedforward(cfg, settings, log)
    out.mkdir(parents=True, exist_ok=True)
    env = make_training_env(cfg, settings)
    lay = env_layout(native_env(env))
    doc = {"config": cfg.to_dict(), "env_settings": settings, "layout": lay,
           "command": command or prior.get("command"), "resumes": list(prior.get("resumes", [])),
           "feedforward": fit.to_dict() if fit is not None else prior.get("feedforward")}
    # keep the prior history (validation, best, wall time) until the next checkpoint
    write_json(out / RUN_FILE, {**prior, **doc})
    if resume:
        model = _resumed_model(out, cfg, lay, env, doc, log)
        history, wall0 = prior.get("validation", []), float(prior.get("wall_s", 0.0))
        if doc["feedforward"] is not None:  # interrupted before the fit's checkpoints, maybe
            fit = FeedforwardFit.from_dict(doc["feedforward"])
    else:
        model = build_for_config(cfg, env, lay, tensorboard_log=tensorboard_dir(out))
        history, wall0 = [], fit.wall_s if fit is not None else 0.0  # the fit is part of the run
    run = _Run(out, cfg, settings, lay, model, doc, history, prior.get("best"), wall0, threads,
               progress, log)
    interrupted = False
    try:
        run.start(fit)
        run.learn(resume)
    except KeyboardInterrupt:
        interrupted = True
        log(f"interrupted at step {model.num_timesteps}: checkpoint saved; continue with "
            "--resume")
    finally:
        run.bar.close()
    run.checkpoint(interrupted)
    rec = run.record(interrupted)
    try:
        if run.best is None:  # interrupted in the untrained agent's validation
            raise KeyboardInterrupt
        _finalise(out, cfg, rec, run.validator)
    finally:
        env.close()
    return rec


def _resumed_model(out: Path, cfg: AgentConfig, lay: dict[str, Any], env: ResidualShaping,
                   doc: dict[str, Any], log: Callable[[str], None]) -> BaseAlgorithm:
    """Load the checkpoint of ``out`` on ``env``, its env streams reseeded (``doc["resumes"]``)."""
    model = load_model(cfg, lay, out / CHECKPOINT / MODEL_FILE, env=env,
                       tensorboard_log=tensorboard_dir(out))
    if cfg.hyper.get("per_axis") and not cfg.hyper.get("actor_net"):
        mask_cross_axis(model)
    buf = out / CHECKPOINT / REPLAY_BUFFER
    if buf.is_file() and hasattr(model, "load_replay_buffer"):
        model.load_replay_buffer(buf)
    env_seed = resume_seed(cfg.seed, model.num_timesteps)
    model.set_random_seed(env_seed)  # SB3's load re-seeded the env with cfg.seed
    doc["resumes"].append({"steps": int(model.num_timesteps), "env_seed": env_seed})
    log(f"resuming at step {model.num_timesteps} of {cfg.timesteps}")
    return model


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
                 log: Callable[[str], None]) -> FeedforwardFit | None:
    """Fit the least-squares feed-forward of ``cfg`` (None unless ``cfg.init == "lstsq"``)."""
    if cfg.init != "lstsq":
        return None
    if cfg.hyper.get("actor_net"):
        raise ValueError(f"init 'lstsq' needs a linear actor (actor_net []), not actor_net "
                         f"{list(cfg.hyper['actor_net'])}; use init 'zero' (--init zero)")
    n_curves, iters = fit_budget(cfg)
    return fit_feedforward(cfg, scale=settings["residual_scale"], squash=ACTOR_SQUASH[cfg.algo],
                           n_curves=n_curves, iters=iters, log=log)


def _finalise(out: Path, cfg: AgentConfig, rec: TrainRecord, validator: Validator) -> None:
    """Record, in the best agent's ``agent.json``, the run and a check RMSE to reproduce."""
    agent = load_sb3_agent(out)
    group = next(iter(validator.groups))
    ref = validator.groups[group][0]
    r = simulate_agent(agent, ref, seed=0)
    rec["check"] = {"reference": "random", "split": "validation",
                    "reference_seed": validator.seeds[0], "group": group,
                    "reference_options": dict(validator.options[group]),
                    "duration_s": cfg.episode_duration, "noise_seed": 0,
                    "rmse_true": [float(x) * DISPLAY_SCALE for x in r.metrics.rmse_true],
                    "rmse_measured": [float(x) * DISPLAY_SCALE for x in r.metrics.rmse_measured],
                    "units": list(DISPLAY_UNITS.values())}
    rec["best_record"] = agent.record.get("best")
    doc = agent_document(agent.config, agent.env_settings, agent.layout, dict(rec))
    write_json(out / AGENT_FILE, doc)
