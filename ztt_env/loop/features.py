"""The signals a policy sees in the loop, and their normalisation (one copy for env and laws).

The env's observation (:class:`ztt_env.envs.ZTTStageEnv`) and any compiled
law fitted on it (the linear law of :mod:`baselines`) see the same
per-axis signals, each divided by a physical scale so that a unit weight is
a sensible size:

| signal | scale |
|---|---|
| measured error ``q_meas - r`` [m, rad] | :data:`ERROR_SCALE` |
| velocity estimate [m/s, rad/s] | :data:`VEL_SCALE` |
| base effort, disturbance estimate [effort units] | :data:`EFFORT_SCALE` |
| reference lookahead ``r(t + τ) - r(t)`` [m, rad] | :data:`LOOKAHEAD_SCALE` |
"""

from __future__ import annotations

import numpy as np

from ztt_env.references import DEFAULT_AMPLITUDE

__all__ = ["ERROR_SCALE", "VEL_SCALE", "EFFORT_SCALE", "LOOKAHEAD_SCALE"]

#: Normalisation of tracking errors in observation and reward [m, rad, rad].
ERROR_SCALE = np.array([1e-7, 1e-6, 1e-6])
#: Normalisation of velocities [m/s, rad/s].
VEL_SCALE = np.array([1e-4, 2e-3, 1e-3])
#: Normalisation of efforts and of the disturbance estimate [effort units].
EFFORT_SCALE = np.array([20.0, 20.0, 20.0])
#: Normalisation of the reference lookahead: the references' default amplitude [m, rad].
LOOKAHEAD_SCALE = np.asarray(DEFAULT_AMPLITUDE, dtype=np.float64).copy()

for _a in (ERROR_SCALE, VEL_SCALE, EFFORT_SCALE, LOOKAHEAD_SCALE):
    _a.flags.writeable = False
