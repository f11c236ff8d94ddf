"""The linear residual law over a base law: a template, built for each base.

This module imports its base law from the zero law
(:mod:`ztt_env.loop.zero_law`); :func:`ztt_env.loop.codegen.specialise`
writes the copy that imports another base's, which is a law module like any
other (:class:`baselines.LinearResidual` names it). Its packed row is the
base's row, then the block of :mod:`baselines.linear_kernels`; its state is
the base's, then the law's own (``L_*``).

Each sample: the residual from the previous sample's base effort and
disturbance estimate (and the hysteresis features, if packed), then the
base's step; the effort is the base's plus the residual, and the base's
observer sees the total effort applied.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from baselines.linear_kernels import (
    L_DHAT,
    L_HH,
    L_UBASE,
    N_LIN_STATE,
    N_RES,
    R_HYST,
    hysteresis_features,
    residual_axis,
)

# the base law: the one import codegen rebinds
from ztt_env.loop.zero_law import N_PARAMS as BASE_N_PARAMS
from ztt_env.loop.zero_law import N_STATE as BASE_N_STATE
from ztt_env.loop.zero_law import observe as base_observe
from ztt_env.loop.zero_law import step as base_step

__all__ = ["N_PARAMS", "N_STATE", "step", "observe", "BASE_N_PARAMS", "BASE_N_STATE"]

N_PARAMS = BASE_N_PARAMS + N_RES
N_STATE = BASE_N_STATE + N_LIN_STATE
_O = BASE_N_PARAMS  # the block's offset in the packed row
_X = BASE_N_STATE  # the law's own state, after the base's
# its slices (numba slices a tuple only by constants: each bound is a global)
_UB, _UB_END = _X + L_UBASE, _X + L_UBASE + 3
_DH, _DH_END = _X + L_DHAT, _X + L_DHAT + 3
_HS, _HS_END = _X + L_HH, _X + N_LIN_STATE
_NO_FEATURES = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True, error_model="numpy", inline="always")
def step(p: tuple, s: tuple, q: tuple, qd: tuple, r: tuple, rd: tuple, rdd: tuple, sat: float,
         ref_pos: np.ndarray, ri: int, kr: int) -> tuple:
    """One sample: the base's effort plus the residual (interface: ``ztt_env.loop.zero_law``)."""
    ub = s[_UB:_UB_END]
    dh = s[_DH:_DH_END]
    hs = s[_HS:_HS_END]
    f = _NO_FEATURES
    if p[_O + R_HYST] != 0.0:
        f, hs = hysteresis_features(p, _O, hs, r[0], r[1], r[2])
    lr0 = residual_axis(p, _O, 0, q[0], qd[0], ub[0], dh[0], f[0], f[3], ref_pos, ri, kr)
    lr1 = residual_axis(p, _O, 1, q[1], qd[1], ub[1], dh[1], f[1], f[4], ref_pos, ri, kr)
    lr2 = residual_axis(p, _O, 2, q[2], qd[2], ub[2], dh[2], f[2], f[5], ref_pos, ri, kr)
    u, bu, bd, bs = base_step(p[:_O], s[:_X], q, qd, r, rd, rdd, sat, ref_pos, ri, kr)
    return (u[0] + lr0, u[1] + lr1, u[2] + lr2), bu, bd, bs + bu + bd + hs


@njit(cache=True, error_model="numpy", inline="always")
def observe(p: tuple, s: tuple, q: tuple, qd: tuple, u: tuple) -> tuple:
    """Advance the base's observer with the total effort applied; keep the law's own state."""
    return base_observe(p[:_O], s[:_X], q, qd, u) + s[_X:]
