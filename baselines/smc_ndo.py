"""SMC with the nonlinear disturbance observer (paper Eqs. 9-14)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from baselines.smc import SMC, SMCGains
from ztt_env.loop import kernels as K
from ztt_env.paper import paper_results

__all__ = ["SMCNDOGains", "SMCNDO"]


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
    is the total effort applied (base plus any residual), passed through
    :meth:`observe`. The law and the observer are the compiled
    :func:`ztt_env.loop.kernels.law_core` and :func:`~ztt_env.loop.kernels.ndo_core`.
    """

    kind = K.KIND_SMC_NDO
    name = "smc_ndo"
    gains_type = SMCNDOGains

    def _fill(self, cp: np.ndarray) -> None:
        super()._fill(cp)
        for ax in range(3):
            cp[K.C_AXIS + K.C_STRIDE * ax + K.G_L] = self.gains.l[ax]  # type: ignore[union-attr]
