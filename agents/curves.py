"""The training curves of an agent: ``random`` references of the train split, by band.

An :class:`~agents.config.AgentConfig`'s ``curves`` names how its curves are
drawn: a curve in each speed band in turn (``"bands"``, ``"bands+moves"``) or
all with its ``reference_options`` (``"single"``). The fits, the reward
weights and the RL episodes draw from these; validation draws the same bands
from the validation split (:mod:`agents.validation`).
"""

from __future__ import annotations

from typing import Any

from agents.config import AgentConfig
from ztt_env.params import StageParams
from ztt_env.protocol import (
    BANDS_WITH_MOVES,
    SPEED_BANDS,
    Band,
    band_references,
    random_references,
    reference_seeds,
    training_plants,
)
from ztt_env.references import Reference

__all__ = ["curve_bands", "band_options", "training_curves", "training_set"]


def curve_bands(cfg: AgentConfig) -> tuple[Band, ...] | None:
    """Return the bands of ``cfg``'s curves (:class:`ztt_env.protocol.Band`), or None.

    ``curves="bands"``: :data:`ztt_env.protocol.SPEED_BANDS`; ``"bands+moves"``:
    :data:`ztt_env.protocol.BANDS_WITH_MOVES`; ``"single"``: None (one spread).
    """
    return {"bands": SPEED_BANDS, "bands+moves": BANDS_WITH_MOVES}.get(cfg.curves)


def band_options(cfg: AgentConfig) -> dict[str, dict[str, Any]]:
    """Return the ``random``-curve options of each band of ``cfg``, by band name.

    ``cfg.reference_options`` with each band's options on top
    (:func:`curve_bands`; empty for ``curves="single"``).
    """
    return {b.name: {**cfg.reference_options, **b.options()} for b in curve_bands(cfg) or ()}


def training_curves(cfg: AgentConfig, seeds: Any) -> list[Reference]:
    """Return the train-split ``random`` curves of ``cfg`` with the given reference seeds.

    With bands (:func:`curve_bands`) curve ``i`` is in band ``i mod n_bands``; else
    all are drawn with ``reference_options``. Each has ``episode_duration``
    seconds of path.
    """
    bands = curve_bands(cfg)
    if bands is not None:
        return band_references("train", seeds, duration=cfg.episode_duration, bands=bands,
                               **cfg.reference_options)
    return random_references("train", seeds, duration=cfg.episode_duration,
                             **cfg.reference_options)


def training_set(cfg: AgentConfig, n: int, seed: int | None = None
                 ) -> tuple[list[Reference], list[StageParams], list[int]]:
    """Return the curves, plants and sensor-noise seeds a fit of ``cfg`` trains on.

    Parameters
    ----------
    cfg : AgentConfig
        Its curves (:func:`training_curves`) and ``randomize``.
    n : int
        Curves, >= 1.
    seed : int, optional
        Seed of the curves' and plants' draw (default ``cfg.seed``).

    Returns
    -------
    refs : list of Reference
        ``n`` train-split curves.
    plants : list of StageParams
        Training plants (:func:`ztt_env.protocol.training_plants`, around the config's
        nominal plant) with ``randomize``, else the nominal plant ``n`` times.
    noise_seeds : list of int
        ``0 .. n-1``.
    """
    seed = cfg.seed if seed is None else int(seed)
    refs = training_curves(cfg, reference_seeds("train", n, seed=seed))
    nominal = cfg.nominal_plant()
    plants = (list(training_plants(n, seed=seed, nominal=nominal)) if cfg.randomize
              else [nominal] * n)
    return refs, plants, list(range(n))
