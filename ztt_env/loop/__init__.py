"""The compiled closed loop: plant and controller law in one numba loop, batched.

Simulator infrastructure under the env and the baselines: the loop written
once (:mod:`~ztt_env.loop.loop_kernels`) and built for each law
(:mod:`~ztt_env.loop.codegen`; a law's interface: :mod:`~ztt_env.loop.zero_law`),
what every loop shares (:mod:`~ztt_env.loop.kernels`), the
running metrics (:mod:`~ztt_env.loop.accumulators`), the controller interface
(:mod:`~ztt_env.loop.controller`), controllers by name
(:mod:`~ztt_env.loop.registry`) and the runners (:mod:`~ztt_env.loop.closed_loop`:
:class:`LoopBatch`, :func:`simulate`, :func:`simulate_batch`). Nothing here
knows a law or its gains; :mod:`baselines` holds the paper's laws and controllers.
"""

from __future__ import annotations

from ztt_env.loop.closed_loop import (
    DEFAULT_GUARD,
    BatchResult,
    ClosedLoopResult,
    LoopBatch,
    simulate,
    simulate_batch,
)
from ztt_env.loop.controller import Controller, NoController
from ztt_env.loop.kernels import ZERO3
from ztt_env.loop.registry import controller_by_name, controller_names, resolve_controller

__all__ = ["BatchResult", "ClosedLoopResult", "Controller", "DEFAULT_GUARD", "LoopBatch",
           "NoController", "controller_by_name", "controller_names", "resolve_controller",
           "simulate", "simulate_batch", "ZERO3"]
