"""A base controller plus a linear residual law, both in the compiled loop.

Per axis ``k`` the residual effort is

``u_res,k = s_k · squash(w_k · x_k)``,
``x_k = [e_k / E_k, v_k / V_k, u_base,k / U_k, d̂_k / U_k, 1, (r_k(t + τ_1) - r_k(t)) / A_k, …]``

with ``e`` the measured error, ``v`` the velocity estimate, ``u_base`` and
``d̂`` the base law's effort and NDO estimate of the previous sample, and the
reference lookahead at ``τ_m`` ahead; the scales ``E, V, U, A`` are those of
the env's observation (:mod:`ztt_env.loop.features`), so the weights of a
policy fitted on the env's observation are the law's. ``squash`` is ``tanh``
(SAC, TD3) or a clip to [-1, 1] (PPO), and ``s`` bounds the residual. The
total effort is ``u_base + u_res``; the NDO sees it.

The law runs inside :func:`ztt_env.loop.kernels.closed_loop`, so
:func:`baselines.simulate`, :func:`baselines.simulate_batch`, the tuner's
evaluator and the env (as the base an RL agent learns on) all run it
compiled, without torch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ztt_env.loop import kernels as K
from ztt_env.loop.controller import Controller
from ztt_env.loop.features import (
    EFFORT_SCALE,
    ERROR_SCALE,
    LINEAR_FEATURES,
    LOOKAHEAD_SCALE,
    VEL_SCALE,
)
from ztt_env.validation import check_choice, check_per_axis

__all__ = ["LinearResidual", "SQUASHES"]

#: Squashing functions of the law, by name (the packed code is the index).
SQUASHES: tuple[str, ...] = ("tanh", "clip")
_N_FIXED = len(LINEAR_FEATURES)


class LinearResidual(Controller):
    """``base`` plus a compiled per-axis linear residual law (see the module docstring).

    Parameters
    ----------
    base : Controller
        The base controller (its law and gains run unchanged).
    weights : array_like, shape (3, 5 + n_lookahead)
        Per axis, the weights of ``error, velocity, base_effort, ndo_estimate,
        bias`` then of each lookahead sample, on the normalised signals
        (dimensionless: the residual before the bound is ``squash(w · x)``).
    scale : float or 3 floats
        Bound ``s`` of the residual per axis [effort units], >= 0.
    lookahead : sequence of int
        Offsets ``τ_m`` of the lookahead samples [plant samples], each >= 1, at
        most :data:`ztt_env.loop.kernels.MAX_LOOKAHEAD` of them.
    squash : {"tanh", "clip"}

    Raises
    ------
    ValueError
        On a base that is not a Controller, weights of the wrong shape or not
        finite, or an invalid bound, lookahead or squash.
    """

    def __init__(self, base: Controller, weights: Any, scale: Any,
                 lookahead: Any = (), squash: str = "tanh") -> None:
        if not isinstance(base, Controller) or isinstance(base, LinearResidual):
            raise ValueError(f"base={base!r} must be a controller without a residual law")
        offsets = tuple(int(x) for x in lookahead)
        if len(offsets) > K.MAX_LOOKAHEAD or any(x < 1 for x in offsets):
            raise ValueError(f"lookahead={tuple(lookahead)!r} must be at most "
                             f"{K.MAX_LOOKAHEAD} offsets >= 1 [plant samples]")
        w = np.array(weights, dtype=float)
        want = (3, _N_FIXED + len(offsets))
        if w.shape != want or not np.all(np.isfinite(w)):
            raise ValueError(f"weights of shape {w.shape} must be {want} finite values (per "
                             f"axis: {', '.join(LINEAR_FEATURES)}, then {len(offsets)} "
                             "lookahead samples)")
        self.base = base
        self.weights = w
        self.weights.flags.writeable = False
        self.scale = np.asarray(check_per_axis("scale", scale, strictly_positive=False))
        self.lookahead = offsets
        self.squash = check_choice("squash", squash, SQUASHES)
        self.kind = base.kind
        self.name = f"{base.name}+linear"
        super().__init__(base.gains, base.dt, base.anti_windup)

    def pack(self) -> np.ndarray:
        """Return the base law's packed parameters, shape (N_CTRL,)."""
        return self.base.pack()

    def pack_residual(self) -> np.ndarray:
        """Return the packed residual law, shape (N_RES,), the normalisation folded in."""
        rp = np.zeros(K.N_RES)
        rp[K.R_ON] = 1.0
        rp[K.R_SQUASH] = float(SQUASHES.index(self.squash))
        rp[K.R_NLA] = float(len(self.lookahead))
        rp[K.R_SCALE:K.R_SCALE + 3] = self.scale
        rp[K.R_OFF:K.R_OFF + len(self.lookahead)] = self.lookahead
        for ax in range(3):
            g = K.R_W + K.F_STRIDE * ax
            w = self.weights[ax]
            rp[g + K.F_ERR] = w[0] / ERROR_SCALE[ax]
            rp[g + K.F_VEL] = w[1] / VEL_SCALE[ax]
            rp[g + K.F_UBASE] = w[2] / EFFORT_SCALE[ax]
            rp[g + K.F_DHAT] = w[3] / EFFORT_SCALE[ax]
            rp[g + K.F_BIAS] = w[4]
            rp[g + K.F_LA:g + K.F_LA + len(self.lookahead)] = w[_N_FIXED:] / LOOKAHEAD_SCALE[ax]
        return rp

    def __call__(self, *args: Any, **kwargs: Any) -> np.ndarray:
        """Not available: the law needs the reference ahead; it runs in the compiled loop.

        Raises
        ------
        NotImplementedError
            Always: run it through :func:`baselines.simulate`,
            :func:`baselines.simulate_batch` or the env.
        """
        raise NotImplementedError("a LinearResidual needs the reference ahead of now: run it "
                                  "with baselines.simulate, simulate_batch or the env")

    def to_dict(self) -> dict[str, Any]:
        """Return the law as a JSON-serialisable dict (the base by name and gains)."""
        return {"base": self.base.name,
                "gains": None if self.base.gains is None else self.base.gains.to_dict(),
                "weights": self.weights.tolist(), "scale": self.scale.tolist(),
                "lookahead": list(self.lookahead), "squash": self.squash,
                "features": [*LINEAR_FEATURES, *(f"lookahead_{t}" for t in self.lookahead)]}

    def __repr__(self) -> str:
        return (f"LinearResidual({self.base!r}, lookahead={self.lookahead}, "
                f"squash={self.squash!r})")
