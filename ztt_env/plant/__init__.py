"""The simulated stage: packed parameters, batched state and compiled kernels."""

from ztt_env.plant.api import OpenLoopResult, Plant, simulate_open_loop
from ztt_env.plant.kernel import FLAG_PROBE, FLAG_SAT
from ztt_env.plant.packing import (
    N_PARAMS,
    allocation_matrix,
    bouc_wen_span,
    pack_batch,
    pack_params,
    small_signal_stroke_per_volt,
    stroke_rho,
    zoh_axis,
)
from ztt_env.plant.state import PlantState, empty_state

__all__ = [
    "FLAG_PROBE",
    "FLAG_SAT",
    "N_PARAMS",
    "OpenLoopResult",
    "Plant",
    "allocation_matrix",
    "small_signal_stroke_per_volt",
    "stroke_rho",
    "PlantState",
    "bouc_wen_span",
    "empty_state",
    "pack_batch",
    "pack_params",
    "simulate_open_loop",
    "zoh_axis",
]
