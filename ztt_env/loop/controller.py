"""The interface of a controller in the compiled loop (what the loop and the env need).

A controller is a law the compiled closed loop knows by an integer code
(:data:`ztt_env.loop.kernels.KIND_PID` ...) plus its packed parameters
(:meth:`Controller.pack`). The paper's controllers, their gains and their
factories live above this layer, in :mod:`baselines`; this module defines only
what every controller shares, so that the simulator and the Gymnasium env can
run any of them without importing :mod:`baselines`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from ztt_env.loop import kernels as K
from ztt_env.params import DEFAULT_DT, NominalModel, nominal_model
from ztt_env.validation import check_number

__all__ = ["Controller", "NoController"]


class Controller:
    """A per-axis baseline controller (docs/model.md §3).

    Subclasses set :attr:`kind` (the code of the compiled law) and implement
    :meth:`_fill` (write their gains into the packed vector). The law itself
    exists once, compiled (:func:`ztt_env.loop.kernels.law_core` and
    :func:`~ztt_env.loop.kernels.ndo_core`): the closed loop runs it and
    :meth:`__call__` / :meth:`observe` call it one sample at a time.

    The nominal model ``m, c, k`` always comes from the paper's identified
    transfer functions (:func:`ztt_env.nominal_model`), never from the plant.
    """

    kind: ClassVar[int] = K.KIND_NONE
    name: ClassVar[str] = "none"

    def __init__(self, gains: Any = None, dt: float = DEFAULT_DT,
                 anti_windup: bool = True) -> None:
        self.gains = gains
        self.dt = check_number("dt", dt, 0.0, 1e-2, lo_open=True, unit="s")
        self.anti_windup = bool(anti_windup)
        self.model: NominalModel = nominal_model()
        self.reset()

    # ------------------------------------------------------------------ packing
    def pack(self) -> np.ndarray:
        """Return the packed parameters for the compiled loop, shape (N_CTRL,)."""
        cp = np.zeros(K.N_CTRL)
        cp[K.C_KIND] = self.kind
        cp[K.C_DT] = self.dt
        cp[K.C_AW] = float(self.anti_windup)
        for ax in range(3):
            g = K.C_AXIS + K.C_STRIDE * ax
            cp[g + K.G_M] = self.model.m[ax]
            cp[g + K.G_C] = self.model.c[ax]
            cp[g + K.G_K] = self.model.k[ax]
        self._fill(cp)
        return K.finish_pack(cp)

    def pack_residual(self) -> np.ndarray:
        """Return the packed linear residual law, shape (N_RES,): none (zeros) by default.

        A controller that adds a compiled linear law to its base (see
        :func:`ztt_env.loop.kernels.residual_core`) returns its row here.
        """
        return np.zeros(K.N_RES)

    def _fill(self, cp: np.ndarray) -> None:  # noqa: B027 - optional hook
        """Write the gains into ``cp`` (the base controller has none)."""

    # ------------------------------------------------------------- Python law
    def reset(self) -> None:
        """Clear the controller state (integrators, observer)."""
        self.state = np.zeros(K.N_CSTATE)

    def __call__(self, q_meas: Sequence[float], vel: Sequence[float], ref_pos: Sequence[float],
                 ref_vel: Sequence[float], ref_acc: Sequence[float]) -> np.ndarray:
        """Compute the effort for one sample (the compiled law, called from Python).

        Parameters
        ----------
        q_meas, vel : array_like, shape (3,)
            Measured pose [m, rad] and its velocity estimate [m/s, rad/s].
        ref_pos, ref_vel, ref_acc : array_like, shape (3,)
            Reference position, velocity and acceleration (SI).

        Returns
        -------
        numpy.ndarray, shape (3,)
            Effort (effort units). Call :meth:`observe` afterwards with the
            effort actually applied and the saturation flag.
        """
        inputs = (q_meas, vel, ref_pos, ref_vel, ref_acc)
        try:
            x = np.array(inputs, dtype=float)  # (5, 3): one check for the common case
        except ValueError:
            x = np.empty(0)
        if x.shape != (5, 3) or not np.isfinite(x).all():
            for nm, a in zip(("q_meas", "vel", "ref_pos", "ref_vel", "ref_acc"), inputs,
                             strict=True):
                arr = np.asarray(a, dtype=float)
                if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                    raise ValueError(f"{nm}={arr!r} must be 3 finite values")
        q, qd, r, rd, rdd = x
        self._last = (q, qd)
        u = np.empty(3)
        K.law_step(self._packed(), q, qd, r, rd, rdd, self.state, u)
        return u

    def observe(self, applied_effort: Sequence[float], saturated: bool) -> None:
        """Tell the controller the effort applied over the sample and whether it clipped.

        Advances the disturbance observer (SMC-NDO) with the total effort
        applied, as the closed loop does after each plant step.
        """
        self.state[K.S_SATPREV] = 1.0 if saturated else 0.0
        if self.kind != K.KIND_SMC_NDO:
            return
        u = np.array(applied_effort, dtype=float)
        if u.shape != (3,) or not np.all(np.isfinite(u)):
            raise ValueError(f"applied_effort={u!r} must be 3 finite values")
        K.ndo_step(self._packed(), *self._last, u, self.state)

    def _packed(self) -> np.ndarray:
        """Return the packed parameters (N_CTRL,), packed again only when the gains change."""
        key = (self.gains, self.dt, self.anti_windup)
        if getattr(self, "_pack_key", None) != key:
            self._pack_cache = self.pack()
            self._pack_key = key
        return self._pack_cache

    @property
    def disturbance_estimate(self) -> np.ndarray:
        """The NDO's current estimate ``d_hat`` (3,) [effort units]; zeros without an NDO."""
        return self.state[K.S_DHAT:K.S_DHAT + 3].copy()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.gains!r})"


class NoController(Controller):
    """No base controller: zero effort (the residual is the whole effort)."""

    kind = K.KIND_NONE
    name = "none"
