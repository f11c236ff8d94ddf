"""PID with anti-windup on amplifier saturation (paper Table 2 gains)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from baselines.base import Gains
from ztt_env.loop import kernels as K
from ztt_env.loop.controller import Controller
from ztt_env.paper import paper_results
from ztt_env.params import DEFAULT_DT

__all__ = ["PIDGains", "PID"]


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

    kind = K.KIND_PID
    name = "pid"

    def __init__(self, gains: PIDGains | None = None, dt: float = DEFAULT_DT,
                 anti_windup: bool = True) -> None:
        gains = PIDGains.paper() if gains is None else gains
        if not isinstance(gains, PIDGains):
            raise ValueError(f"PID needs PIDGains, got {type(gains).__name__}")
        super().__init__(gains, dt, anti_windup)

    def _fill(self, cp: np.ndarray) -> None:
        g: PIDGains = self.gains  # type: ignore[assignment]
        for ax in range(3):
            b = K.C_AXIS + K.C_STRIDE * ax
            cp[b + K.G_KP] = g.kp[ax]
            cp[b + K.G_KI] = g.ki[ax]
            cp[b + K.G_KD] = g.kd[ax]
