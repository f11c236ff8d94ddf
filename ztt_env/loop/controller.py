"""The interface of a controller in the compiled loop (what the loop and the env need).

A controller is a compiled law (a module: :mod:`ztt_env.loop.zero_law` says
what it defines) plus its packed parameters (:meth:`Controller.pack`). The
paper's controllers, their laws, gains and factories live above this layer, in
:mod:`baselines`; this module defines only what every controller shares, so
that the simulator and the Gymnasium env can run any of them without
importing :mod:`baselines`.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import ModuleType
from typing import Any, ClassVar

import numpy as np

from ztt_env.loop import kernels as K
from ztt_env.loop.codegen import ZERO_LAW, law_module, loop_module
from ztt_env.params import DEFAULT_DT, NominalModel, nominal_model
from ztt_env.validation import check_number

__all__ = ["Controller", "NoController"]


class Controller:
    """A per-axis controller of the stage: a compiled law and its gains (docs/model.md §3).

    Subclasses set :attr:`law` (the module name of their compiled law) and
    :attr:`name`, and implement :meth:`_fill` (write their gains into the
    packed row) or :meth:`pack`. The law exists once, compiled: the closed
    loop runs it and :meth:`__call__` / :meth:`observe` call it one sample at
    a time.

    The nominal model ``m, c, k`` (:attr:`model`) always comes from the
    paper's identified transfer functions (:func:`ztt_env.nominal_model`),
    never from the plant.
    """

    #: Module name of the compiled law.
    law: ClassVar[str] = ZERO_LAW
    name: ClassVar[str] = "none"
    #: Whether the law reports a disturbance estimate (the env's observation shows it).
    estimates_disturbance: ClassVar[bool] = False
    #: The base whose env defaults (error bound, action scale) this controller takes
    #: (``ztt_env.envs.defaults``; a name not measured there: those of ``"none"``).
    env_defaults: ClassVar[str] = "none"

    def __init__(self, gains: Any = None, dt: float = DEFAULT_DT,
                 anti_windup: bool = True) -> None:
        self.gains = gains
        self.dt = check_number("dt", dt, 0.0, 1e-2, lo_open=True, unit="s")
        self.anti_windup = bool(anti_windup)
        self.model: NominalModel = nominal_model()
        self.reset()

    def law_module(self) -> ModuleType:
        """Return the module of the compiled law (``step``, ``observe``, ``N_PARAMS``, ...)."""
        return law_module(self.law)

    # ------------------------------------------------------------------ packing
    def pack(self) -> np.ndarray:
        """Return the packed parameters for the compiled law, shape (N_PARAMS,)."""
        cp = np.zeros(self.law_module().N_PARAMS)
        self._fill(cp)
        return cp

    def _fill(self, cp: np.ndarray) -> None:  # noqa: B027 - optional hook
        """Write the gains into ``cp`` (the base controller has none)."""

    # ------------------------------------------------------------- Python law
    def reset(self) -> None:
        """Clear the controller state (the loop's header and the law's state)."""
        self.state = np.zeros(K.S_LAW + self.law_module().N_STATE)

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

        Notes
        -----
        The call sees one reference sample, not the reference ahead: a law that reads
        the reference's future samples (a lookahead) sees them equal to this one here,
        where the closed loop shows it the whole reference.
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
        loop_module(self.law).py_step(self._packed(), self.state[None], q, qd, r, rd, rdd, u)
        return u

    def observe(self, applied_effort: Sequence[float], saturated: bool) -> None:
        """Tell the controller the effort applied over the sample and whether it clipped.

        Advances the law's observer, if it has one (a disturbance observer), with
        the total effort applied, as the closed loop does after each plant step.
        """
        self.state[K.S_SATPREV] = 1.0 if saturated else 0.0
        u = np.array(applied_effort, dtype=float)
        if u.shape != (3,) or not np.all(np.isfinite(u)):
            raise ValueError(f"applied_effort={u!r} must be 3 finite values")
        if not hasattr(self, "_last"):
            return  # no sample yet: nothing to observe
        loop_module(self.law).py_observe(self._packed(), self.state[None], *self._last, u)

    def _packed(self) -> np.ndarray:
        """Return the packed parameters (1, N_PARAMS), packed again only when the gains change."""
        key = (self.gains, self.dt, self.anti_windup)
        if getattr(self, "_pack_key", None) != key:
            self._pack_cache = np.ascontiguousarray(self.pack()[None])
            self._pack_key = key
        return self._pack_cache

    @property
    def disturbance_estimate(self) -> np.ndarray:
        """The law's disturbance estimate ``d_hat`` (3,) [effort units]; zeros without one."""
        return self.state[K.S_DHAT:K.S_DHAT + 3].copy()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.gains!r})"


class NoController(Controller):
    """No base controller: zero effort (the added effort is the whole effort)."""

    law = ZERO_LAW
    name = "none"
