"""A base controller plus a linear residual law, both in the compiled loop.

Per axis ``k`` the residual effort is

``u_res,k = s_k · squash(w_k · x_k)``,
``x_k = [e_k / E_k, v_k / V_k, u_base,k / U_k, d̂_k / U_k, 1, (r_k(t + τ_1) - r_k(t)) / A_k, …]``

with ``e`` the measured error, ``v`` the velocity estimate, ``u_base`` and
``d̂`` the base law's effort and NDO estimate of the previous sample, and the
reference lookahead at ``τ_m`` ahead; optionally (``hysteresis`` weights)
also ``(f_k − f̄_k) / U_k`` and ``f̄_k / U_k``, with ``f`` the nominal
inverse-hysteresis feed-forward of the reference and ``f̄`` its first-order
low-pass at ``hysteresis_cutoff``
(:func:`baselines.linear_kernels.hysteresis_features`: ``f`` is the effort
that, added to the nominal ``r / G0``, cancels the nominal Bouc–Wen loop of
the voltages that effort commands; the reference alone drives it, so it
sees the input path since the last reversal). With an NDO base the cutoff
defaults to the NDO's rate ``l / m``: the NDO already supplies the slow
part ``f̄``, so ``f − f̄`` is what is left for the residual (weights near
``(U_k / s_k, 0)`` for the full correction). The scales ``E, V, U, A`` are those of
the env's observation (:mod:`ztt_env.loop.features`), so the weights of a
policy fitted on the env's observation are the law's. ``squash`` is ``tanh``
(SAC, TD3) or a clip to [-1, 1] (PPO), and ``s`` bounds the residual. The
total effort is ``u_base + u_res``; the NDO sees it.

The law runs inside the compiled closed loop (its law module is
:mod:`baselines.linear_law` built on the base's law), so
:func:`baselines.simulate`, :func:`baselines.simulate_batch`, the tuner's
evaluator and the env (as the base an RL agent learns on) all run it
compiled, without torch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines import linear_kernels as K
from ztt_env.loop.codegen import specialise
from ztt_env.loop.controller import Controller
from ztt_env.loop.features import (
    EFFORT_SCALE,
    ERROR_SCALE,
    LOOKAHEAD_SCALE,
    VEL_SCALE,
)
from ztt_env.params import StageParams, nominal_model
from ztt_env.plant.packing import allocation_matrix, stroke_rho
from ztt_env.validation import check_choice, check_per_axis

#: Cutoff of the hysteresis feed-forward's low-pass for a base without an NDO [rad/s].
HYSTERESIS_CUTOFF_NO_NDO = 2.0 * np.pi * 20.0

__all__ = ["LinearResidual", "SQUASHES", "HYSTERESIS_CUTOFF_NO_NDO", "default_cutoff",
           "LINEAR_FEATURES", "HYSTERESIS_FEATURES"]

#: Squashing functions of the law, by name (the packed code is the index).
SQUASHES: tuple[str, ...] = ("tanh", "clip")
#: Per-axis inputs of the law, before its lookahead samples.
LINEAR_FEATURES: tuple[str, ...] = ("error", "velocity", "base_effort", "ndo_estimate", "bias")
#: Per-axis optional inputs of the law: the high- and low-passed parts of the nominal
#: inverse-hysteresis feed-forward (scale :data:`ztt_env.loop.features.EFFORT_SCALE`).
HYSTERESIS_FEATURES: tuple[str, ...] = ("hysteresis_high", "hysteresis_low")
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
        most :data:`baselines.linear_kernels.MAX_LOOKAHEAD` of them.
    squash : {"tanh", "clip"}
    hysteresis : array_like, shape (3, 2), optional
        Per axis, the weights of the high- and low-passed parts of the
        hysteresis feed-forward, ``f − f̄`` and ``f̄``, each divided by ``U``
        (default: none, the features are not computed).
    hysteresis_cutoff : float or 3 floats, optional
        Cutoff of that low-pass [rad/s], > 0; default :func:`default_cutoff`.

    Raises
    ------
    ValueError
        On a base that is not a Controller, weights of the wrong shape or not
        finite, or an invalid bound, lookahead, squash or cutoff.
    """

    def __init__(self, base: Controller, weights: Any, scale: Any,
                 lookahead: Any = (), squash: str = "tanh", hysteresis: Any = None,
                 hysteresis_cutoff: Any = None) -> None:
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
        hw = np.zeros((3, 2)) if hysteresis is None else np.array(hysteresis, dtype=float)
        if hw.shape != (3, 2) or not np.all(np.isfinite(hw)):
            raise ValueError(f"hysteresis weights of shape {hw.shape} must be (3, 2) finite "
                             f"values (per axis: {', '.join(HYSTERESIS_FEATURES)})")
        self.hysteresis = hw
        self.hysteresis.flags.writeable = False
        self.hysteresis_cutoff = np.asarray(check_per_axis(
            "hysteresis_cutoff",
            default_cutoff(base) if hysteresis_cutoff is None else hysteresis_cutoff))
        self.name = f"{base.name}+linear"
        self.estimates_disturbance = base.estimates_disturbance
        self.env_defaults = base.env_defaults
        super().__init__(base.gains, base.dt, base.anti_windup)

    @property
    def law(self) -> str:  # type: ignore[override]
        """Module name of the law: :mod:`baselines.linear_law` built on the base's law."""
        return specialise("baselines.linear_law", self.base.law).__name__

    def pack(self) -> np.ndarray:
        """Return the law's packed row: the base's, then the residual block (N_RES,)."""
        return np.concatenate([self.base.pack(), self.pack_residual()])

    def pack_residual(self) -> np.ndarray:
        """Return the packed residual block, shape (N_RES,), the normalisation folded in."""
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
            rp[g + K.F_HFF] = self.hysteresis[ax, 0] / EFFORT_SCALE[ax]
            rp[g + K.F_HLP] = self.hysteresis[ax, 1] / EFFORT_SCALE[ax]
            rp[g + K.F_LA:g + K.F_LA + len(self.lookahead)] = w[_N_FIXED:] / LOOKAHEAD_SCALE[ax]
        if np.any(self.hysteresis != 0.0):
            _pack_hysteresis(rp, self.hysteresis_cutoff, self.base.dt)
        return rp

    def hysteresis_series(self, pos: np.ndarray) -> np.ndarray:
        """Return the law's hysteresis features over a reference, from rest.

        Parameters
        ----------
        pos : numpy.ndarray, shape (T, 3)
            Reference pose [m, rad, rad].

        Returns
        -------
        numpy.ndarray, shape (T, 6)
            Per sample ``f − f̄`` of each axis, then ``f̄`` [effort units].
        """
        rp = np.zeros(K.N_RES)
        _pack_hysteresis(rp, self.hysteresis_cutoff, self.base.dt)
        return K.hysteresis_feature_series(rp, np.ascontiguousarray(pos, dtype=float))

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
                "features": [*LINEAR_FEATURES, *(f"lookahead_{t}" for t in self.lookahead)],
                "hysteresis_features": list(HYSTERESIS_FEATURES),
                "hysteresis": self.hysteresis.tolist(),
                "hysteresis_cutoff": self.hysteresis_cutoff.tolist()}

    def __repr__(self) -> str:
        return (f"LinearResidual({self.base!r}, lookahead={self.lookahead}, "
                f"squash={self.squash!r})")


def default_cutoff(base: Controller) -> np.ndarray:
    """Return the default cutoff of the hysteresis feed-forward's low-pass.

    Parameters
    ----------
    base : Controller
        The law's base.

    Returns
    -------
    numpy.ndarray, shape (3,)
        The NDO's rate ``l / m`` per axis [rad/s] (nominal ``m``) for a base
        with an NDO of positive gain, else :data:`HYSTERESIS_CUTOFF_NO_NDO`.
    """
    gains = base.gains
    if base.estimates_disturbance and getattr(gains, "l", None) is not None:
        rate = np.broadcast_to(np.asarray(gains.l, dtype=float), (3,)) / nominal_model().m
        if np.all(rate > 0.0) and np.all(np.isfinite(rate)):
            return rate.copy()
    return np.full(3, HYSTERESIS_CUTOFF_NO_NDO)


def _pack_hysteresis(rp: np.ndarray, cutoff: np.ndarray, dt: float) -> None:
    """Write the nominal plant's inverse-hysteresis constants into a packed block ``rp``."""
    p = StageParams()
    a = allocation_matrix(p)  # v - v_bias = A u
    rho = stroke_rho(p)
    g0 = np.asarray(p.dc_gain, dtype=float)
    rp[K.R_HYST] = 1.0
    rp[K.R_HM:K.R_HM + 9] = (rho * a / g0[None, :]).ravel()
    rp[K.R_HAI:K.R_HAI + 9] = np.linalg.inv(a).ravel()
    rp[K.R_HU:K.R_HU + 3] = (rho - 1.0) / g0
    rp[K.R_HBW:K.R_HBW + 3] = (p.bw_alpha, p.bw_beta, p.bw_gamma)
    rp[K.R_HVLO] = p.v_min - p.v_bias
    rp[K.R_HVHI] = p.v_max - p.v_bias
    rp[K.R_HLP:K.R_HLP + 3] = 1.0 - np.exp(-np.asarray(cutoff) * dt)
