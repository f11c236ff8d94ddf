"""The paper's baseline controllers (PID, SMC, SMC-NDO), their gains and factories.

The closed-loop runners (:func:`simulate`, :func:`simulate_batch`,
:class:`LoopBatch`) live in :mod:`ztt_env.loop`, the layer below; they are
re-exported here because every use of a baseline runs one.
"""

from __future__ import annotations

from typing import Any

from baselines.base import Gains
from baselines.linear_residual import LinearResidual
from baselines.pid import PID, PIDGains
from baselines.smc import SMC, SMCGains
from baselines.smc_ndo import SMCNDO, SMCNDOGains
from ztt_env.loop.closed_loop import (
    BatchResult,
    ClosedLoopResult,
    LoopBatch,
    simulate,
    simulate_batch,
)
from ztt_env.loop.controller import Controller, NoController
from ztt_env.loop.registry import controller_names, normalise_name, registered_factory
from ztt_env.params import DEFAULT_DT
from ztt_env.validation import check_choice

#: Controller classes by name (each one's ``name``; its law is the module ``law`` names).
CONTROLLERS: dict[str, type[Controller]] = {
    c.name: c for c in (NoController, PID, SMC, SMCNDO)}
#: Gain classes by controller name.
GAINS: dict[str, type[Gains]] = {
    c.name: g for c, g in ((PID, PIDGains), (SMC, SMCGains), (SMCNDO, SMCNDOGains))}


def make_controller(name: str, gains: Gains | dict[str, Any] | None = None,
                    dt: float = DEFAULT_DT) -> Controller:
    """Build a controller by name: ``"none"``, ``"pid"``, ``"smc"``, ``"smc_ndo"``, or another.

    A name not of :data:`CONTROLLERS` is one registered in
    :mod:`ztt_env.loop.registry` (an entry point, or
    :func:`~ztt_env.loop.registry.register_controller`).

    Parameters
    ----------
    name : str
        Controller name.
    gains : Gains or dict, optional
        Gains (a dict is passed to the gain class, :func:`gains_type`); default
        the paper's Table 2 (a registered controller's: its defaults).
    dt : float
        Sample period [s].

    Raises
    ------
    ValueError
        On an unknown name or invalid gains.
    """
    key = normalise_name(name)
    if key not in CONTROLLERS:
        check_choice("controller", key, sorted({*CONTROLLERS, *controller_names()}))
        factory = registered_factory(key)
        if isinstance(gains, dict):
            gains = gains_type(key).from_dict(gains)
        return factory(gains, dt)
    if key == "none":
        return NoController(None, dt)
    if isinstance(gains, dict):
        gains = GAINS[key].from_dict(gains)
    return CONTROLLERS[key](gains, dt)  # type: ignore[call-arg]


def gains_type(name: str) -> type[Gains]:
    """Return the gain class of controller ``name`` (a registered one's: its defaults' class).

    Raises
    ------
    ValueError
        On an unknown name, or a controller without a :class:`Gains` class.
    """
    key = normalise_name(name)
    if key in GAINS:
        return GAINS[key]
    gains = registered_factory(key)(None, DEFAULT_DT).gains
    if not isinstance(gains, Gains):
        raise ValueError(f"controller {key!r} has gains {gains!r}, not a baselines.Gains")
    return type(gains)


__all__ = [
    "BatchResult", "CONTROLLERS", "ClosedLoopResult", "Controller", "GAINS", "Gains",
    "LinearResidual",
    "LoopBatch", "NoController", "PID", "PIDGains", "SMC", "SMCGains", "SMCNDO", "SMCNDOGains",
    "gains_type", "make_controller", "simulate", "simulate_batch",
]
