"""The signals a policy sees in the loop, and their normalisation (one copy for env and law).

The env's observation (:class:`ztt_env.envs.ZTTStageEnv`) and the compiled
linear residual law (:func:`ztt_env.loop.kernels.residual_core`,
:class:`baselines.LinearResidual`) see the same per-axis signals, each
divided by a physical scale so that a unit weight is a sensible size:

| signal | scale |
|---|---|
| measured error ``q_meas - r`` [m, rad] | :data:`ERROR_SCALE` |
| velocity estimate [m/s, rad/s] | :data:`VEL_SCALE` |
| base effort, NDO estimate [effort units] | :data:`EFFORT_SCALE` |
| reference lookahead ``r(t + τ) - r(t)`` [m, rad] | :data:`LOOKAHEAD_SCALE` |
| hysteresis feed-forward (linear law only) [effort units] | :data:`EFFORT_SCALE` |
"""

from __future__ import annotations

import numpy as np

from ztt_env.references import DEFAULT_AMPLITUDE

__all__ = ["ERROR_SCALE", "VEL_SCALE", "EFFORT_SCALE", "LOOKAHEAD_SCALE", "LINEAR_FEATURES",
           "HYSTERESIS_FEATURES"]

#: Normalisation of tracking errors in observation and reward [m, rad, rad].
ERROR_SCALE = np.array([1e-7, 1e-6, 1e-6])
#: Normalisation of velocities [m/s, rad/s].
VEL_SCALE = np.array([1e-4, 2e-3, 1e-3])
#: Normalisation of efforts and of the NDO estimate [effort units].
EFFORT_SCALE = np.array([20.0, 20.0, 20.0])
#: Normalisation of the reference lookahead: the references' default amplitude [m, rad].
LOOKAHEAD_SCALE = np.asarray(DEFAULT_AMPLITUDE, dtype=np.float64).copy()
#: Per-axis inputs of the linear residual law, before its lookahead samples.
LINEAR_FEATURES: tuple[str, ...] = ("error", "velocity", "base_effort", "ndo_estimate", "bias")
#: Per-axis optional inputs of the linear residual law: the high- and low-passed parts of
#: the nominal inverse-hysteresis feed-forward (scale :data:`EFFORT_SCALE`).
HYSTERESIS_FEATURES: tuple[str, ...] = ("hysteresis_high", "hysteresis_low")

for _a in (ERROR_SCALE, VEL_SCALE, EFFORT_SCALE, LOOKAHEAD_SCALE):
    _a.flags.writeable = False
