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
from ztt_env.loop.registry import normalise_name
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
    """Build a controller by name (``"none"``, ``"pid"``, ``"smc"``, ``"smc_ndo"``).

    Parameters
    ----------
    name : str
        Controller name.
    gains : Gains or dict, optional
        Gains (a dict is passed to the gain class); default the paper's Table 2.
    dt : float
        Sample period [s].

    Raises
    ------
    ValueError
        On an unknown name or invalid gains.
    """
    key = normalise_name(name)
    check_choice("controller", key, CONTROLLERS)
    if key == "none":
        return NoController(None, dt)
    if isinstance(gains, dict):
        gains = GAINS[key].from_dict(gains)
    return CONTROLLERS[key](gains, dt)  # type: ignore[call-arg]


__all__ = [
    "BatchResult", "CONTROLLERS", "ClosedLoopResult", "Controller", "GAINS", "Gains",
    "LinearResidual",
    "LoopBatch", "NoController", "PID", "PIDGains", "SMC", "SMCGains", "SMCNDO", "SMCNDOGains",
    "make_controller", "simulate", "simulate_batch",
]
