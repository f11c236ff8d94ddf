"""A training run's directory: its files, and what a resumed run continues with.

Layout of a run's directory ``out`` (:func:`agents.rl.train.train` writes it):

- ``agent.json``, ``model.zip``: the best agent so far (:mod:`agents.rl.agent`);
- ``run.json`` (:data:`RUN_FILE`): the config, the env settings, the layout,
  the fit and the training record (validation history, best entry, wall time);
- ``checkpoint/`` (:data:`CHECKPOINT`): the latest learner state (model,
  replay buffer, step count) for ``--resume``;
- ``validation.json``, ``validation.png``: the validation curve;
- ``tb/``: TensorBoard logs, when tensorboard is installed.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import AgentConfig
from agents.hyper import with_default_hyper
from agents.json_files import as_json
from agents.rl.agent import MODEL_FILE
from agents.train_dir import clear_train_outputs

__all__ = ["CHECKPOINT", "RUN_FILE", "REPLAY_BUFFER", "VALIDATION_FILE", "VALIDATION_FIGURE",
           "TENSORBOARD_DIR", "prepare_out", "saved_run", "config_fields", "resume_config",
           "resumed_config", "resume_seed", "tensorboard_dir"]

#: The learner's latest state, under ``out``.
CHECKPOINT = "checkpoint"
#: The run's record, under ``out``.
RUN_FILE = "run.json"
#: The off-policy learner's replay buffer, under :data:`CHECKPOINT`.
REPLAY_BUFFER = "replay_buffer.pkl"
#: The validation history and its figure, under ``out``.
VALIDATION_FILE, VALIDATION_FIGURE = "validation.json", "validation.png"
#: TensorBoard's logs, under ``out``.
TENSORBOARD_DIR = "tb"


def prepare_out(out: Path, force: bool, resume: bool) -> None:
    """Check the output directory of a run; with ``force``, clear what a run writes there.

    Raises
    ------
    ValueError
        ``out`` is a file; a resume without a checkpoint; a non-empty ``out``
        without ``force``.
    """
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
        clear_train_outputs(out)  # an earlier agent of either kind, linear.json too


def saved_run(out: Path) -> tuple[AgentConfig, dict[str, Any]]:
    """Return the config and the whole record of the run in ``out`` (its ``run.json``).

    Raises
    ------
    ValueError
        An unreadable ``run.json``.
    """
    path = out / RUN_FILE
    try:
        prior = json.loads(path.read_text())
        return AgentConfig.from_dict(prior["config"]), prior
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"--resume: unreadable {str(path)!r} ({exc!r})") from None


def config_fields(cfg: AgentConfig) -> dict[str, Any]:
    """Return every field of ``cfg`` by name (all of them given, for :func:`resume_config`)."""
    return {f.name: getattr(cfg, f.name) for f in fields(AgentConfig)}


def _resolved(cfg: AgentConfig) -> dict[str, Any]:
    """``cfg`` with its default hyperparameters, as it reads back from JSON."""
    return as_json(with_default_hyper(cfg).to_dict())


def resume_config(saved: AgentConfig, given: Mapping[str, Any], out: str | Path) -> AgentConfig:
    """Return the config a run of ``saved`` resumes with, given options set explicitly.

    Each given option is compared with the run's as it resolves: put into the
    run's config (which re-derives what depends on it, e.g. the lookahead of a
    ``control_decimation``), with the default hyperparameters under both.

    Parameters
    ----------
    saved : AgentConfig
        The run's config (:func:`saved_run`).
    given : mapping
        :class:`AgentConfig` fields set explicitly (:func:`config_fields` for
        a whole config). ``timesteps`` may extend the run (a smaller total
        than the run's keeps the run's); any other field must equal the run's.
    out : str or Path
        The run's directory, for the message.

    Returns
    -------
    AgentConfig
        ``saved`` with the extended ``timesteps``.

    Raises
    ------
    ValueError
        One line naming the first option that differs from the run's.
    """
    run = _resolved(saved)
    for key, value in given.items():
        if key == "timesteps":
            continue
        try:
            changed = _resolved(saved.replace(**{key: value}))[key] != run[key]
        except ValueError:  # the value does not even combine with the run's other options
            changed = True
        if changed:
            raise ValueError(f"--resume: {key}={value!r} differs from the run in {str(out)!r} "
                             f"({key}={getattr(saved, key)!r}); drop the option to resume, or "
                             "start a new run with --force")
    steps = max(int(given.get("timesteps", saved.timesteps)), saved.timesteps)
    return saved.replace(timesteps=steps)


def resumed_config(out: str | Path, given: Mapping[str, Any]) -> AgentConfig:
    """Return the config to resume the run in ``out`` with (:func:`resume_config`)."""
    saved, _ = saved_run(Path(out))
    return resume_config(saved, given, out)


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


def tensorboard_dir(out: Path) -> str | None:
    """Return the run's TensorBoard directory, or None without the tensorboard extra."""
    try:
        import tensorboard  # noqa: F401  # optional (the tensorboard extra): is it installed?
    except ImportError:
        return None
    return str(out / TENSORBOARD_DIR)
