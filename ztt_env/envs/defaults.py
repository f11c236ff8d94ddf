"""Per-base-controller defaults of the env: safety bound and residual scale.

Both come from the base controller's own error on the env's default
training curves (``random``, 2 s path proper, training split) with zero
residual, measured by ``python benchmarks/env_defaults.py 200`` (200 curves,
on the nominal plant and on 200 randomised training plants; docs/reports/env-defaults.md has
the full table). The rules:

- ``error_bound`` = twice the largest peak true-pose error on any axis over
  all those runs (lead-in and dwell included), rounded up to one significant
  digit: every base reaches and finishes the path with the default bound,
  with room for a residual of the default scale.
- the *cancelling effort* :data:`CANCEL_EFFORT` (per axis) = the 95th
  percentile over curves of the per-curve peak of the effort that would
  cancel the base's own true error through the nominal model, ``m ë + c ė +
  k e`` [effort units] (the larger of the nominal and the randomised
  plants), rounded up to two significant digits: an effort that large can
  cancel the base's whole error at every instant on 95 % of the training
  curves. With ``"none"`` the error is the reference itself, so it is the
  effort that tracks the curves alone.
- ``residual_scale`` = :data:`EXPLORATION_FRACTION` (0.1) of the cancelling
  effort: the largest of 1, 0.3 and 0.1 at which random actions as an RL
  learner starts with them (``clip(N(0, 1), -1, 1)``, independent per agent
  step and axis, SB3's initial Gaussian exploration) end no episode early on
  any base (16 episodes per base, randomised plants, the env's defaults
  otherwise; at 0.3 of it 2, 5 and 9 of 16 end early over SMC-NDO, PID and
  none, and at 1 all 16 on every base;
  ``benchmarks/env_defaults.py`` measures it). A learned law that needs more
  authority says so: the fitted linear residual takes three times the
  cancelling effort (``agents.env_settings.BOUND_FACTOR``).

Measured (peak true error over 200 + 200 runs [µm or µrad, the largest
axis, θx for all]; 95th-percentile peak cancelling effort Z, θx, θy):

=========  ==========  ======================  ===========  ================  ====================
base       peak error  p95 peak effort         error_bound  cancelling effort residual_scale
=========  ==========  ======================  ===========  ================  ====================
none       369.2 µrad  15.9, 733.5, 193.5      8e-4         16, 740, 200      1.6, 74, 20
pid        329.4 µrad  9.18, 537.3, 90.9       7e-4         9.2, 540, 91      0.92, 54, 9.1
smc        68.9 µrad   1.20, 103.1, 12.4       2e-4         1.2, 110, 13      0.12, 11, 1.3
smc_ndo    13.9 µrad   0.327, 20.3, 0.843      3e-5         0.33, 21, 0.85    0.033, 2.1, 0.085
=========  ==========  ======================  ===========  ================  ====================

(SMC-NDO's θx true RMSE on these curves: median 1.9 µrad, 95th percentile
4.5 µrad nominal, 5.4 µrad randomised.) A :class:`ztt_env.loop.Controller`
instance (e.g. tuned gains, or a base with a linear residual law) takes the
defaults its :attr:`~ztt_env.loop.Controller.env_defaults` names (a law of
your own without a row here: those of ``none``, the loosest bound); the
bound stays hard whatever the scale (actions are clipped to [-1, 1]).
"""

from __future__ import annotations

from types import MappingProxyType

from ztt_env.loop.controller import Controller
from ztt_env.validation import check_choice

__all__ = ["ERROR_BOUND", "CANCEL_EFFORT", "EXPLORATION_FRACTION", "RESIDUAL_SCALE",
           "default_error_bound", "default_cancel_effort", "default_residual_scale", "BASES"]

#: The base controllers measured here, by name.
BASES: tuple[str, ...] = ("none", "pid", "smc", "smc_ndo")
#: Default safety bound on the true error [m or rad], per base controller (in the order of
#: :data:`BASES`).
ERROR_BOUND = MappingProxyType(dict(zip(BASES, (8e-4, 7e-4, 2e-4, 3e-5), strict=True)))
#: Effort that cancels the base's own error on 95 % of the training curves, per axis
#: (Z, θx, θy) [effort units], per base controller (by law, as :data:`ERROR_BOUND`).
CANCEL_EFFORT = MappingProxyType(dict(zip(BASES, (
    (16.0, 740.0, 200.0),
    (9.2, 540.0, 91.0),
    (1.2, 110.0, 13.0),
    (0.33, 21.0, 0.85),
), strict=True)))
#: The env's default ``residual_scale`` as a fraction of :data:`CANCEL_EFFORT`: random
#: full-range exploration ends no episode early at it (the module docstring).
EXPLORATION_FRACTION = 0.1
#: Default effort of a full action per axis (Z, θx, θy) [effort units], per base controller.
RESIDUAL_SCALE = MappingProxyType({
    name: tuple(float(f"{EXPLORATION_FRACTION * x:.2g}") for x in effort)
    for name, effort in CANCEL_EFFORT.items()})


def _check(base: str | Controller) -> str:
    """Return the key of ``base``'s defaults: a name, or a Controller's ``env_defaults``."""
    if isinstance(base, Controller):
        return base.env_defaults if base.env_defaults in ERROR_BOUND else "none"
    return check_choice("base controller", base, sorted(ERROR_BOUND))


def default_error_bound(base: str | Controller) -> float:
    """Default ``error_bound`` [m or rad] for a base controller (a law's name or a Controller)."""
    return ERROR_BOUND[_check(base)]


def default_cancel_effort(base: str | Controller) -> tuple[float, float, float]:
    """Effort (3,) [effort units] that cancels a base's error on 95 % of the training curves.

    ``base`` is a law's name or a :class:`~ztt_env.loop.Controller` (its law's).
    """
    return CANCEL_EFFORT[_check(base)]  # type: ignore[return-value]


def default_residual_scale(base: str | Controller) -> tuple[float, float, float]:
    """Default ``residual_scale`` (3,) [effort units] for a base controller.

    ``base`` is a law's name (``"none"``, ``"pid"``, ``"smc"``, ``"smc_ndo"``)
    or a :class:`~ztt_env.loop.Controller`, which takes its law's defaults.
    """
    return RESIDUAL_SCALE[_check(base)]
