"""What every compiled closed loop shares, whatever its law: layouts and small kernels.

The closed loop itself is written once, in :mod:`ztt_env.loop.loop_kernels`,
against one law; :mod:`ztt_env.loop.codegen` builds it for each law. What does
not depend on the law is here:

- the controller state's header (:data:`S_UBASE`, :data:`S_DHAT`,
  :data:`S_SATPREV`; the law's own state follows from :data:`S_LAW`), which
  the loop writes and the env observes;
- the running-metric columns (``A_*``, :data:`N_ACC`);
- the serial/phased choice (:func:`use_phased`), the added-effort series
  (:func:`series_at`) and the switching ``tanh`` laws may use (:func:`tanh`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ztt_env.slots import Slots

__all__ = ["S_UBASE", "S_DHAT", "S_SATPREV", "S_LAW", "N_ACC", "PHASED_MAX_STEPS", "ZERO3",
           "use_phased", "series_at", "tanh", "TANH_SERIES_MAX"]

# Controller state (per plant): the header the loop writes, then the law's own state.
_CS = Slots()
S_UBASE = _CS.add(3)  # the law's reported base effort of the last sample [effort units]
S_DHAT = _CS.add(3)  # its reported disturbance estimate (0 without one) [effort units]
S_SATPREV = _CS.add()  # 1 if an amplifier clipped on the last sample
S_LAW = _CS.size  # start of the law's state (its N_STATE entries)

# Running-metric accumulator columns (per plant).
_ACC = Slots()
A_SSE_MEAS = _ACC.add(3)  # sum of squared measured-pose error
A_SSE_TRUE = _ACC.add(3)  # sum of squared true-pose error
A_MAX_MEAS = _ACC.add(3)  # max |measured error|
A_MAX_TRUE = _ACC.add(3)  # max |true error|
A_SSU = _ACC.add(3)  # sum of squared total effort
A_MAXU = _ACC.add(3)  # max |total effort|
A_N = _ACC.add()  # samples accumulated
A_SAT = _ACC.add()  # saturated samples
A_PROBE = _ACC.add()  # samples with a probe out of range
A_DIVERGED = _ACC.add()  # 1 if the true error left the guard (the run stopped there)
N_ACC = _ACC.size

#: Chunks shorter than this (and batches of more than one) run phase by phase.
PHASED_MAX_STEPS = 4
#: Three zeros: the disturbance estimate a law without one reports.
ZERO3 = (0.0, 0.0, 0.0)


@njit(cache=True)
def use_phased(n_envs: int, n_steps: int) -> bool:
    """Return whether the closed loop runs a chunk sample by sample across the batch.

    The one place the serial/phased choice is made: short chunks of a batch
    (the vector env) interleave the plants; a single plant or a long chunk runs
    plant by plant with its state in registers. Both give the same numbers.
    """
    return n_envs > 1 and n_steps < PHASED_MAX_STEPS


@njit(cache=True)
def series_at(a: np.ndarray, i: int, k: int, ax: int) -> float:
    """Entry ``k`` of an ``(n_envs, R, 3)`` input: none (R = 0), held (R = 1) or per sample."""
    r = a.shape[1]
    if r == 0:
        return 0.0
    return a[i, 0 if r == 1 else k, ax]


#: Taylor coefficients of tanh, x**3 .. x**15 (2**(2n)(2**(2n)-1) B_2n / (2n)!).
_TANH_C = (-1.0 / 3.0, 2.0 / 15.0, -17.0 / 315.0, 62.0 / 2835.0, -1382.0 / 155925.0,
           21844.0 / 6081075.0, -929569.0 / 638512875.0)
#: Below this |x| the series through x**15 is exact to < 1e-18 relative (next term
#: 5.9e-4 x**17): only the rounding of its evaluation is left (0.51 ulp, tested).
TANH_SERIES_MAX = 0.1


@njit(cache=True, error_model="numpy")
def tanh(x: float) -> float:
    """``tanh(x)``: a short odd series for the small ``|x|`` of a switching term, else libm.

    A sliding variable is almost always far below 0.1 in a tracking loop,
    where libm's ``tanh`` (an ``expm1`` and a division behind sign and range
    branches) cost about 12 ns of a sample's ~150 ns in the vector env.
    Measured against 120-bit values on ``|x| < 0.1``: within 0.51 ulp of the
    exact value (libm's ``tanh``: 1.6 ulp); at most 2 ulp from ``math.tanh``
    (tested).
    """
    if abs(x) < TANH_SERIES_MAX:
        c3, c5, c7, c9, c11, c13, c15 = _TANH_C
        x2 = x * x
        t = x + x * x2 * (c3 + x2 * (c5 + x2 * (c7 + x2 * (c9 + x2 * (c11 + x2 * (
            c13 + x2 * c15))))))
        return math.copysign(t, x)  # odd, and tanh(-0.0) = -0.0 as in libm
    return math.tanh(x)
