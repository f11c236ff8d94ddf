"""``ztt train --algo linear``: fit, validate and write a linear residual agent.

``ztt train --algo linear`` (the command's default) fits a
:class:`baselines.LinearResidual` over its base on training curves
(:func:`agents.linear.fit.fit_linear_residual`), scores it on the validation
curves (:class:`agents.validation.Validator`: every axis of every band within
:data:`agents.validation.LIMIT` of the base), and if that fails, validates the
fit with some axes' weights switched off (:func:`mask_order`: first the axes
it hurt, then every other mask), keeping the admissible one that scores
lowest; with none admissible the agent is the base alone. It writes the
agent (:mod:`agents.linear.agent`) with every stage's validation.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.config import AgentConfig
from agents.curves import training_set
from agents.env_settings import resolve_settings
from agents.hyper import fit_budget
from agents.linear.agent import LinearAgent, lookahead_offsets, save_linear_agent
from agents.linear.fit import fit_linear_residual
from agents.validation import Validator, axes_to_switch_off
from baselines.linear_residual import LinearResidual

__all__ = ["train_linear"]

def _masked(law: LinearResidual, axes: list[int]) -> LinearResidual:
    w, hw = law.weights.copy(), law.hysteresis.copy()
    w[axes] = 0.0
    hw[axes] = 0.0
    return LinearResidual(law.base, w, law.scale, law.lookahead, law.squash, hysteresis=hw,
                          hysteresis_cutoff=law.hysteresis_cutoff)


def mask_order(harmed: list[int]) -> list[list[int]]:
    """Return the masks (axes switched off) to validate after a refused fit, in order.

    Parameters
    ----------
    harmed : list of int
        The axes the full fit hurt (:func:`agents.validation.axes_to_switch_off`).

    Returns
    -------
    list of list of int
        Every non-empty proper subset of the axes (0, 1, 2) once: ``harmed``
        first (if it is one), then by number of axes off, then in axis order.
    """
    masks = [[a for a in range(3) if bits >> a & 1] for bits in range(1, 7)]
    masks.sort(key=lambda m: (len(m), m))
    first = sorted(int(a) for a in harmed)
    if first in masks:
        masks.remove(first)
        masks.insert(0, first)
    return masks


def train_linear(cfg: AgentConfig, out: str | Path, *, log: Callable[[str], None],
                 command: str | None = None) -> dict[str, Any]:
    """Fit, validate and write the linear residual agent of ``cfg`` into ``out``.

    Parameters
    ----------
    cfg : AgentConfig
        Base and gains, curves (``curves``, ``episode_duration``,
        ``randomize``), lookahead, ``hysteresis``, ``residual_scale`` (default: 3 × the env's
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
    n, iters = fit_budget(cfg)
    settings = resolve_settings(cfg.replace(reward_weights=(1.0, 1.0, 1.0)))
    base = cfg.controller()
    refs, plants, seeds = training_set(cfg, n)
    fit = fit_linear_residual(base, refs, plants, seeds, scale=settings["residual_scale"],
                              lookahead=lookahead_offsets(cfg), squash="tanh", iters=iters,
                              hysteresis=cfg.hysteresis, log=log)
    log(f"validation: {cfg.val_curves} curves in each of the groups (validation split)")
    validator = Validator(cfg)
    history: list[dict[str, Any]] = []

    def validate(law: LinearResidual, stage: str, **extra: Any) -> dict[str, Any]:
        s = validator.score(LinearAgent(law, cfg))
        entry = {"stage": stage, **extra, **s, "wall_s": time.perf_counter() - t0}
        history.append(entry)
        log(f"validation ({stage}): {validator.describe(s)}")
        return entry

    chosen = fit.law
    entry = validate(fit.law, "linear")
    if not entry["admissible"]:
        best: tuple[dict[str, Any], LinearResidual] | None = None
        for off in mask_order(axes_to_switch_off(entry)):
            law = _masked(fit.law, off)
            e = validate(law, "linear-masked", masked_axes=off)
            if e["admissible"] and (best is None or e["score"] < best[0]["score"]):
                best = (e, law)
        if best is not None:
            entry, chosen = best
        else:
            chosen = _masked(fit.law, [0, 1, 2])  # the base alone: nothing admissible
            entry = validate(chosen, "base", masked_axes=[0, 1, 2])
    record = {"validation": history, "best": entry, "fit": fit.to_dict(),
              "settings": settings, "wall_s": time.perf_counter() - t0, "command": command,
              "curves": {"n": n, "split": "train", "seed": cfg.seed}}
    save_linear_agent(out, LinearAgent(chosen, cfg, record))
    return record
