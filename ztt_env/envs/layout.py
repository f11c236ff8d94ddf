"""The env's observation layout: where each signal sits, written down once.

Per agent step the observation is, in this order (each block 3 entries, one
per axis Z, θx, θy; normalised by :mod:`ztt_env.loop.features`):

| block | first entry | content |
|---|---|---|
| error | :data:`OBS_ERROR` (0) | measured error ``q_meas - r`` |
| velocity | :data:`OBS_VEL` (3) | velocity estimate |
| base effort | :data:`OBS_UBASE` (6) | the base law's effort of the last sample |
| NDO estimate | :data:`OBS_DHAT` (9) | the base's disturbance estimate (0 without an NDO) |
| lookahead ``m`` | :data:`OBS_LOOKAHEAD` + 3 m (12, 15, ...) | ``r(t + τ_m) - r(t)`` |
| previous action | after the lookahead | the last clipped action |

The layout is the same for every base controller, so one env id has one
observation space; only the lookahead's length changes it
(:func:`obs_dim`). The packed task layout that the compiled step reads has
its slots named here too (``L_*``).
"""

from __future__ import annotations

__all__ = ["OBS_ERROR", "OBS_VEL", "OBS_UBASE", "OBS_DHAT", "OBS_LOOKAHEAD", "obs_dim",
           "lookahead_entry", "prev_action_entry", "L_DECIM", "L_REWARD_TRUE", "L_LOOKAHEAD"]

OBS_ERROR = 0
OBS_VEL = 3
OBS_UBASE = 6
OBS_DHAT = 9
OBS_LOOKAHEAD = 12

# slots of the task's packed layout array (int64): decimation, reward on the true pose,
# then the lookahead offsets [plant samples]
L_DECIM = 0
L_REWARD_TRUE = 1
L_LOOKAHEAD = 2


def obs_dim(n_lookahead: int) -> int:
    """Return the observation size for ``n_lookahead`` lookahead samples."""
    return OBS_LOOKAHEAD + 3 * int(n_lookahead) + 3


def lookahead_entry(m: int, axis: int) -> int:
    """Return the entry of lookahead sample ``m`` (0-based) of ``axis``."""
    return OBS_LOOKAHEAD + 3 * int(m) + int(axis)


def prev_action_entry(n_lookahead: int, axis: int) -> int:
    """Return the entry of the previous action of ``axis``."""
    return OBS_LOOKAHEAD + 3 * int(n_lookahead) + int(axis)
