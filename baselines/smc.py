"""Sliding-mode control with a PID sliding surface (paper Eqs. 4-6, tanh switching)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from baselines.base import Gains
from ztt_env.loop import kernels as K
from ztt_env.loop.controller import Controller
from ztt_env.paper import paper_results
from ztt_env.params import DEFAULT_DT

__all__ = ["SMCGains", "SMC"]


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

    kind = K.KIND_SMC
    name = "smc"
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
        for ax in range(3):
            b = K.C_AXIS + K.C_STRIDE * ax
            cp[b + K.G_LP] = g.lambda_p[ax]  # type: ignore[union-attr]
            cp[b + K.G_LI] = g.lambda_i[ax]  # type: ignore[union-attr]
            cp[b + K.G_LD] = g.lambda_d[ax]  # type: ignore[union-attr]
            cp[b + K.G_A1] = g.a1[ax]  # type: ignore[union-attr]
            cp[b + K.G_A2] = g.a2[ax]  # type: ignore[union-attr]
