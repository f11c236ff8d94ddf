"""A linear residual agent: the fitted law of :mod:`agents.linear_fit`, validated, on disk.

``ztt train --algo linear`` (the command's default) fits a
:class:`baselines.LinearResidual` over its base on training curves, scores it
on the validation curves (:class:`agents.validation.Validator`: every axis of
every band within :data:`agents.validation.LIMIT` of the base), retries with
the axes it hurts switched off, and writes the agent as one JSON file,
``linear.json``: the config, the law (base name and gains, weights, bound,
lookahead), the fit's and validation's record. It runs in the compiled loop
(no torch), so evaluating it costs what its base costs.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import INIT_CURVES, INIT_ITERS, AgentConfig
from agents.envs import resolve_settings, training_curves
from agents.linear_fit import fit_linear_residual
from agents.validation import Validator
from baselines.linear_residual import LinearResidual
from ztt_env.files import write_text_atomic
from ztt_env.params import StageParams
from ztt_env.protocol import reference_seeds, training_plants
from ztt_env.validation import check_int

__all__ = ["LinearAgent", "LINEAR_FILE", "FORMAT", "train_linear", "load_linear_agent",
           "law_from_dict"]

#: The file of a linear agent.
LINEAR_FILE = "linear.json"
#: Its format tag.
FORMAT = "ztt-linear-agent/1"
AXIS_NAMES = ("Z", "θx", "θy")


@dataclass
class LinearAgent:
    """A base controller with a fitted linear residual law.

    Attributes
    ----------
    law : LinearResidual
    config : AgentConfig
    record : dict
        The fit's and validation's record.
    """

    law: LinearResidual
    config: AgentConfig
    record: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """A short label, e.g. ``"smc_ndo+linear"``."""
        return self.law.name

    def controller(self, dt: float = 1e-4) -> LinearResidual:
        """Return the law (a controller of the compiled loop)."""
        if abs(dt - self.law.dt) > 1e-15:
            raise ValueError(f"the agent runs at dt={self.law.dt!r} s, not {dt!r} s")
        return self.law


def law_from_dict(data: dict[str, Any], config: AgentConfig) -> LinearResidual:
    """Rebuild a law from :meth:`baselines.LinearResidual.to_dict` over ``config``'s base."""
    return LinearResidual(config.controller(), data["weights"], data["scale"],
                          data["lookahead"], data["squash"])


def load_linear_agent(directory: Path) -> LinearAgent:
    """Load ``directory/linear.json``.

    Raises
    ------
    ValueError
        An unreadable file or one of another format.
    """
    path = directory / LINEAR_FILE
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != FORMAT:
            raise ValueError(f"format {doc.get('format')!r}, not {FORMAT!r}")
        config = AgentConfig.from_dict(doc["config"])
        law = law_from_dict(doc["law"], config)
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"agent {str(directory)!r}: unreadable {LINEAR_FILE} ({exc})") from None
    return LinearAgent(law, config, doc.get("record", {}))


def _curves(cfg: AgentConfig, n: int) -> tuple[list[Any], list[StageParams], list[int]]:
    seeds = reference_seeds("train", n, seed=cfg.seed)
    refs = training_curves(cfg, seeds)
    plants = training_plants(n, seed=cfg.seed) if cfg.randomize else [StageParams()] * n
    return refs, list(plants), list(range(n))


def lookahead_offsets(cfg: AgentConfig) -> tuple[int, ...]:
    """Return the config's lookahead as the law's offsets [plant samples]."""
    n_la, spacing = cfg.lookahead
    return tuple(int(m * spacing * cfg.control_decimation) for m in range(1, n_la + 1))


def _masked(law: LinearResidual, axes: list[int]) -> LinearResidual:
    w = law.weights.copy()
    w[axes] = 0.0
    return LinearResidual(law.base, w, law.scale, law.lookahead, law.squash)


def train_linear(cfg: AgentConfig, out: str | Path, *, log: Callable[[str], None],
                 command: str | None = None) -> dict[str, Any]:
    """Fit, validate and write the linear residual agent of ``cfg`` into ``out``.

    Parameters
    ----------
    cfg : AgentConfig
        Base and gains, curves (``curves``, ``episode_duration``,
        ``randomize``), lookahead, ``residual_scale`` (default: 3 × the env's
        per-base default), ``hyper["init_curves"]`` and ``hyper["init_iters"]``.
    out : str or Path
        The agent's directory (created).
    log : callable
        Receives one line per step.
    command : str, optional
        The command line, recorded.

    Returns
    -------
    dict
        The record written into ``linear.json`` (``validation`` entries,
        ``best``, ``fit``, ``wall_s``).
    """
    t0 = time.perf_counter()
    n = check_int("init_curves", cfg.hyper.get("init_curves", INIT_CURVES), lo=1)
    iters = check_int("init_iters", cfg.hyper.get("init_iters", INIT_ITERS), lo=0)
    settings = resolve_settings(cfg.replace(reward_weights=(1.0, 1.0, 1.0)))
    base = cfg.controller()
    refs, plants, seeds = _curves(cfg, n)
    fit = fit_linear_residual(base, refs, plants, seeds, scale=settings["residual_scale"],
                              lookahead=lookahead_offsets(cfg), squash="tanh", iters=iters,
                              log=log)
    log(f"validation: {cfg.val_curves} curves in each of the groups (validation split)")
    validator = Validator(cfg)
    history: list[dict[str, Any]] = []

    def validate(law: LinearResidual, stage: str, **extra: Any) -> dict[str, Any]:
        s = validator.score(LinearAgent(law, cfg))
        entry = {"stage": stage, **extra, **s, "wall_s": time.perf_counter() - t0}
        history.append(entry)
        groups = ", ".join(f"{g} {s[g]:.4f}" for g in validator.groups)
        hurt = "".join(f", {AXIS_NAMES[a]} hurt" for a in s["harmed_axes"])
        log(f"validation ({stage}): score {s['score']:.4f} ({groups}"
            f"{'' if s['admissible'] else ', rejected' + hurt})")
        return entry

    chosen = fit.law
    entry = validate(fit.law, "linear")
    off = [int(a) for a in entry["harmed_axes"]]
    if not entry["admissible"] and 0 < len(off) < 3:
        chosen = _masked(fit.law, off)
        entry = validate(chosen, "linear-masked", masked_axes=off)
    if not entry["admissible"]:
        chosen = _masked(fit.law, [0, 1, 2])  # the base alone: nothing admissible was found
        entry = validate(chosen, "base", masked_axes=[0, 1, 2])
    record = {"validation": history, "best": entry, "fit": fit.to_dict(),
              "settings": settings, "wall_s": time.perf_counter() - t0, "command": command,
              "curves": {"n": n, "split": "train", "seed": cfg.seed}}
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "config": cfg.to_dict(), "law": chosen.to_dict(), "record": record}
    write_text_atomic(d / LINEAR_FILE, json.dumps(doc, indent=2, default=_jsonable) + "\n")
    return record


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON-serialisable")
