"""SMC with the nonlinear disturbance observer (paper Eqs. 9-14): its law and gains."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from baselines import smc
from baselines.smc import SMC, SMCGains
from baselines.smc import step as smc_step
from ztt_env.paper import paper_results
from ztt_env.slots import Slots

__all__ = ["SMCNDOGains", "SMCNDO", "step", "observe", "N_PARAMS", "N_STATE"]

# packed parameters: the SMC's row (baselines.smc), then the observer's, per axis
_P = Slots(smc.N_PARAMS)
P_L = _P.add(3)  # observer gain l [effort s/m]
P_L_M = _P.add(3)  # derived: l/m, c/m, k/m
P_C_M = _P.add(3)
P_K_M = _P.add(3)
N_PARAMS = _P.size
# state: the error integral (3), then the observer's z (3) [effort units]
S_Z = 3
N_STATE = 6


@njit(cache=True, error_model="numpy", inline="always")
def step(p: tuple, s: tuple, q: tuple, qd: tuple, r: tuple, rd: tuple, rdd: tuple, sat: float,
         ref_pos: np.ndarray, ri: int, kr: int) -> tuple:
    """One sample of SMC-NDO: the SMC's effort minus ``d̂ = z + l x2`` (interface: zero_law)."""
    us, _, _, integ = smc_step(p, s, q, qd, r, rd, rdd, sat, ref_pos, ri, kr)
    d0 = s[S_Z] + p[P_L] * qd[0]
    d1 = s[S_Z + 1] + p[P_L + 1] * qd[1]
    d2 = s[S_Z + 2] + p[P_L + 2] * qd[2]
    u = (us[0] - d0, us[1] - d1, us[2] - d2)
    return u, u, (d0, d1, d2), (integ[0], integ[1], integ[2], s[S_Z], s[S_Z + 1], s[S_Z + 2])


@njit(cache=True, error_model="numpy", inline="always")
def axis_observer(p: tuple, ax: int, q: float, qd: float, u: float, z: float) -> float:
    """Return the observer state ``z`` of one axis one sample on (forward Euler).

    ``z' = -(l/m) z - (l/m)(l x2) - l f(x) - (l/m) u`` with
    ``f = -(c/m) x2 - (k/m) x1``; ``u`` is the total effort applied.
    """
    lgain = p[P_L + ax]
    lm = p[P_L_M + ax]
    f = -p[P_C_M + ax] * qd - p[P_K_M + ax] * q
    zdot = -lm * z - lm * (lgain * qd) - lgain * f - lm * u
    return z + p[smc.P_DT] * zdot


@njit(cache=True, error_model="numpy", inline="always")
def observe(p: tuple, s: tuple, q: tuple, qd: tuple, u: tuple) -> tuple:
    """Advance the observer with the total effort ``u`` applied over the sample."""
    return (s[0], s[1], s[2], axis_observer(p, 0, q[0], qd[0], u[0], s[S_Z]),
            axis_observer(p, 1, q[1], qd[1], u[1], s[S_Z + 1]),
            axis_observer(p, 2, q[2], qd[2], u[2], s[S_Z + 2]))


@dataclass(frozen=True)
class SMCNDOGains(SMCGains):
    """SMC gains plus the observer gain ``l`` (> 0) [effort s/m].

    The estimate converges at the rate ``l / m`` [1/s] (about 38, 58 and
    145 1/s with the paper's l = 100 and the nominal masses).
    """

    l: tuple[float, float, float] | float = 100.0  # noqa: E741 - the paper's symbol
    _strict: ClassVar[tuple[str, ...]] = ("lambda_p", "lambda_i", "lambda_d", "a1", "a2", "l")

    @classmethod
    def paper(cls) -> SMCNDOGains:
        """Return the paper's Table 2 SMC-NDO gains."""
        g = paper_results()["table2_gains"]["SMC-NDO"]
        return cls(**{k: g[k] for k in ("lambda_p", "lambda_i", "lambda_d", "a1", "a2", "l")})


class SMCNDO(SMC):
    """SMC minus the NDO estimate: ``u = u_SMC - d̂``, ``d̂ = z + l x2``.

    ``z' = -(l/m) z - (l/m)(l x2) - l f(x) - (l/m) u`` with
    ``f = -(c/m) x2 - (k/m) x1``, integrated by forward Euler at ``dt``; ``u``
    is the total effort applied (base plus any added effort), passed through
    :meth:`observe`. The law and the observer are this module's compiled
    :func:`step` and :func:`observe`.
    """

    law = __name__
    name = "smc_ndo"
    env_defaults = "smc_ndo"
    gains_type = SMCNDOGains
    estimates_disturbance = True

    def _fill(self, cp: np.ndarray) -> None:
        super()._fill(cp)
        m = np.asarray(self.model.m, dtype=np.float64)
        cp[P_L:P_L + 3] = self.gains.l  # type: ignore[union-attr]
        with np.errstate(divide="ignore", invalid="ignore"):
            cp[P_L_M:P_L_M + 3] = cp[P_L:P_L + 3] / m
            cp[P_C_M:P_C_M + 3] = np.asarray(self.model.c, dtype=np.float64) / m
            cp[P_K_M:P_K_M + 3] = np.asarray(self.model.k, dtype=np.float64) / m
