"""PID with anti-windup on amplifier saturation (paper Table 2 gains): its law and gains."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from baselines.base import Gains
from ztt_env.loop.controller import Controller
from ztt_env.loop.kernels import ZERO3
from ztt_env.paper import paper_results
from ztt_env.params import DEFAULT_DT
from ztt_env.slots import Slots

__all__ = ["PIDGains", "PID", "step", "observe", "N_PARAMS", "N_STATE"]

# packed parameters: the law's compiled row
_P = Slots()
P_DT = _P.add()  # sample period [s]
P_AW = _P.add()  # 1: conditional integration (anti-windup)
P_KP = _P.add(3)  # per axis [effort/m, effort/rad]
P_KI = _P.add(3)  # [effort/(m s)]
P_KD = _P.add(3)  # [effort s/m]
N_PARAMS = _P.size
# state: the integral of the error per axis [m s, rad s]
N_STATE = 3


@njit(cache=True, error_model="numpy", inline="always")
def axis_effort(p: tuple, ax: int, q: float, qd: float, r: float, rd: float, integ: float,
                sat: float) -> tuple[float, float]:
    """Return one axis's effort and its new integral (``sat``: the last sample clipped)."""
    e = q - r
    ed = qd - rd
    if not (p[P_AW] != 0.0 and sat != 0.0):
        integ = integ + e * p[P_DT]
    return -(p[P_KP + ax] * e + p[P_KI + ax] * integ + p[P_KD + ax] * ed), integ


@njit(cache=True, error_model="numpy", inline="always")
def step(p: tuple, s: tuple, q: tuple, qd: tuple, r: tuple, rd: tuple, rdd: tuple, sat: float,
         ref_pos: np.ndarray, ri: int, kr: int) -> tuple:
    """One sample of the PID law (the interface: :mod:`ztt_env.loop.zero_law`)."""
    u0, i0 = axis_effort(p, 0, q[0], qd[0], r[0], rd[0], s[0], sat)
    u1, i1 = axis_effort(p, 1, q[1], qd[1], r[1], rd[1], s[1], sat)
    u2, i2 = axis_effort(p, 2, q[2], qd[2], r[2], rd[2], s[2], sat)
    u = (u0, u1, u2)
    return u, u, ZERO3, (i0, i1, i2)


@njit(cache=True, inline="always")
def observe(p: tuple, s: tuple, q: tuple, qd: tuple, u: tuple) -> tuple:
    """Return the state unchanged (the PID has no observer)."""
    return s


@dataclass(frozen=True)
class PIDGains(Gains):
    """PID gains on SI errors: ``u = -(kp e + ki ∫e + kd ė)``.

    Parameters
    ----------
    kp : float or 3 floats
        Proportional gain [effort/m, effort/rad], >= 0.
    ki : float or 3 floats
        Integral gain [effort/(m s)], > 0.
    kd : float or 3 floats
        Derivative gain [effort s/m], >= 0.
    """

    kp: tuple[float, float, float] | float = 50.0
    ki: tuple[float, float, float] | float = 17.5e6
    kd: tuple[float, float, float] | float = 0.0
    _strict: ClassVar[tuple[str, ...]] = ("ki",)

    @classmethod
    def paper(cls) -> PIDGains:
        """Return the paper's Table 2 gains (kp 50, ki 17.5e6, kd 0)."""
        g = paper_results()["table2_gains"]["PID"]
        return cls(kp=g["kp"], ki=g["ki"], kd=g["kd"])


class PID(Controller):
    """Per-axis PID, ``u = -(kp e + ki ∫e + kd ė)``, ``e = q_meas - q_des``.

    Anti-windup (on by default): the integral is frozen on a sample after one
    on which an amplifier clipped (conditional integration).
    """

    law = __name__
    name = "pid"
    env_defaults = "pid"

    def __init__(self, gains: PIDGains | None = None, dt: float = DEFAULT_DT,
                 anti_windup: bool = True) -> None:
        gains = PIDGains.paper() if gains is None else gains
        if not isinstance(gains, PIDGains):
            raise ValueError(f"PID needs PIDGains, got {type(gains).__name__}")
        super().__init__(gains, dt, anti_windup)

    def _fill(self, cp: np.ndarray) -> None:
        g: PIDGains = self.gains  # type: ignore[assignment]
        cp[P_DT] = self.dt
        cp[P_AW] = float(self.anti_windup)
        cp[P_KP:P_KP + 3] = g.kp
        cp[P_KI:P_KI + 3] = g.ki
        cp[P_KD:P_KD + 3] = g.kd
