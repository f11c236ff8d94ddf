"""Sliding-mode control with a PID sliding surface (paper Eqs. 4-6, tanh switching): law, gains."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from baselines.base import Gains
from ztt_env.loop.controller import Controller
from ztt_env.loop.kernels import ZERO3, tanh
from ztt_env.paper import paper_results
from ztt_env.params import DEFAULT_DT
from ztt_env.slots import Slots

__all__ = ["SMCGains", "SMC", "step", "observe", "N_PARAMS", "N_STATE", "axis_effort"]

# packed parameters: the law's compiled row (per-axis slots: Z, θx, θy)
_P = Slots()
P_DT = _P.add()  # sample period [s]
P_LP = _P.add(3)  # surface gains λp [-], λi [1/s], λd [s]
P_LI = _P.add(3)
P_LD = _P.add(3)
P_A1 = _P.add(3)  # switching gains a1 [effort], a2 [effort]
P_A2 = _P.add(3)
P_M = _P.add(3)  # nominal model m, c, k (ztt_env.nominal_model)
P_C = _P.add(3)
P_K = _P.add(3)
P_MLI_LD = _P.add(3)  # derived (packed, so the law does not divide): m λi/λd, m λp/λd
P_MLP_LD = _P.add(3)
N_PARAMS = _P.size
# state: the integral of the error per axis [m s, rad s]
N_STATE = 3


@njit(cache=True, error_model="numpy", inline="always")
def axis_effort(p: tuple, ax: int, q: float, qd: float, r: float, rd: float, rdd: float,
                integ: float) -> tuple[float, float]:
    """Return one axis's SMC effort (docs/model.md §3) and its new integral.

    ``s = λp e + λi ∫e + λd ė`` and ``u = c x2 + k x1 + m r̈ - m (λi/λd) e
    - m (λp/λd) ė - a1 s - a2 tanh(s)`` [effort units].
    """
    e = q - r
    ed = qd - rd
    integ = integ + e * p[P_DT]
    s = p[P_LP + ax] * e + p[P_LI + ax] * integ + p[P_LD + ax] * ed
    u = (p[P_C + ax] * qd + p[P_K + ax] * q + p[P_M + ax] * rdd - p[P_MLI_LD + ax] * e
         - p[P_MLP_LD + ax] * ed - p[P_A1 + ax] * s - p[P_A2 + ax] * tanh(s))
    return u, integ


@njit(cache=True, error_model="numpy", inline="always")
def step(p: tuple, s: tuple, q: tuple, qd: tuple, r: tuple, rd: tuple, rdd: tuple, sat: float,
         ref_pos: np.ndarray, ri: int, kr: int) -> tuple:
    """One sample of the SMC law (the interface: :mod:`ztt_env.loop.zero_law`)."""
    u0, i0 = axis_effort(p, 0, q[0], qd[0], r[0], rd[0], rdd[0], s[0])
    u1, i1 = axis_effort(p, 1, q[1], qd[1], r[1], rd[1], rdd[1], s[1])
    u2, i2 = axis_effort(p, 2, q[2], qd[2], r[2], rd[2], rdd[2], s[2])
    u = (u0, u1, u2)
    return u, u, ZERO3, (i0, i1, i2)


@njit(cache=True, inline="always")
def observe(p: tuple, s: tuple, q: tuple, qd: tuple, u: tuple) -> tuple:
    """Return the state unchanged (the SMC has no observer)."""
    return s


@dataclass(frozen=True)
class SMCGains(Gains):
    """Gains of the SMC (all > 0; each a float or 3 per-axis floats).

    Parameters
    ----------
    lambda_p : float
        Proportional surface gain [1/m · m = -], ``s = λp e + λi ∫e + λd ė``.
    lambda_i : float
        Integral surface gain [1/s].
    lambda_d : float
        Derivative surface gain [s].
    a1 : float
        Linear switching gain [effort per unit of s].
    a2 : float
        ``tanh`` switching gain [effort].
    """

    lambda_p: tuple[float, float, float] | float = 50.0
    lambda_i: tuple[float, float, float] | float = 13e6
    lambda_d: tuple[float, float, float] | float = 100.0
    a1: tuple[float, float, float] | float = 2.5
    a2: tuple[float, float, float] | float = 0.6
    _strict: ClassVar[tuple[str, ...]] = ("lambda_p", "lambda_i", "lambda_d", "a1", "a2")

    @classmethod
    def paper(cls) -> SMCGains:
        """Return the paper's Table 2 SMC gains."""
        g = paper_results()["table2_gains"]["SMC"]
        return cls(**{k: g[k] for k in ("lambda_p", "lambda_i", "lambda_d", "a1", "a2")})


class SMC(Controller):
    """Per-axis SMC (docs/model.md §3).

    ``s = λp e + λi ∫e + λd ė`` and
    ``u = c x2 + k x1 + m ẍ_des - m (λi/λd) e - m (λp/λd) ė - a1 s - a2 tanh(s)``
    with ``x1, x2`` the measured pose and velocity estimate and ``m, c, k`` the
    nominal model from the paper's transfer functions.
    """

    law = __name__
    name = "smc"
    env_defaults = "smc"
    gains_type: ClassVar[type[Gains]] = SMCGains

    def __init__(self, gains: Gains | None = None, dt: float = DEFAULT_DT,
                 anti_windup: bool = True) -> None:
        gains = self.gains_type.paper() if gains is None else gains  # type: ignore[attr-defined]
        if not isinstance(gains, self.gains_type):
            raise ValueError(f"{type(self).__name__} needs {self.gains_type.__name__}, "
                             f"got {type(gains).__name__}")
        super().__init__(gains, dt, anti_windup)

    def _fill(self, cp: np.ndarray) -> None:
        g = self.gains
        cp[P_DT] = self.dt
        cp[P_LP:P_LP + 3] = g.lambda_p  # type: ignore[union-attr]
        cp[P_LI:P_LI + 3] = g.lambda_i  # type: ignore[union-attr]
        cp[P_LD:P_LD + 3] = g.lambda_d  # type: ignore[union-attr]
        cp[P_A1:P_A1 + 3] = g.a1  # type: ignore[union-attr]
        cp[P_A2:P_A2 + 3] = g.a2  # type: ignore[union-attr]
        m = np.asarray(self.model.m, dtype=np.float64)
        cp[P_M:P_M + 3] = m
        cp[P_C:P_C + 3] = self.model.c
        cp[P_K:P_K + 3] = self.model.k
        with np.errstate(divide="ignore", invalid="ignore"):  # IEEE, as the loop would get
            cp[P_MLI_LD:P_MLI_LD + 3] = m * (cp[P_LI:P_LI + 3] / cp[P_LD:P_LD + 3])
            cp[P_MLP_LD:P_MLP_LD + 3] = m * (cp[P_LP:P_LP + 3] / cp[P_LD:P_LD + 3])
