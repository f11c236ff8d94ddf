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
(:func:`obs_dim`).

The packed arrays of the task that the compiled step
(:mod:`ztt_env.envs.task_kernel`) reads and writes have their slots named here
too, as the loop names its own (``S_*``, ``A_*`` of :mod:`ztt_env.loop.kernels`),
each declared with its size (:class:`ztt_env.slots.Slots`):

| array | shape | slots |
|---|---|---|
| ``settings`` | (CFG_LOOKAHEAD + n_lookahead,) float | ``CFG_*`` (scale, weights, ...) |
| ``bank`` | (3, T, n_rows, 3) float | ``BANK_POS``, ``BANK_VEL``, ``BANK_ACC`` |
| ``bank_meta`` | (2, n_rows) int64 | ``ROW_LEN``, ``ROW_START`` |
| ``member`` | (2, n) int64 | ``M_ROW``, ``M_SAMPLE`` |
| ``episode`` | (n, N_EPISODE) float | ``E_*``: previous action, episode sums, count, return |
| ``out`` | (n, N_OUT) float | ``O_*``: reward, the window's RMS errors |
| ``flags`` | (n, 2) bool | ``FL_TERMINATED``, ``FL_TRUNCATED`` |
"""

from __future__ import annotations

from ztt_env.slots import Slots

__all__ = ["OBS_ERROR", "OBS_VEL", "OBS_UBASE", "OBS_DHAT", "OBS_LOOKAHEAD", "obs_dim",
           "lookahead_entry", "prev_action_entry",
           "CFG_SCALE", "CFG_WEIGHTS", "CFG_ACTION_PENALTY", "CFG_BOUND", "CFG_DECIM",
           "CFG_REWARD_TRUE", "CFG_LOOKAHEAD", "BANK_POS", "BANK_VEL", "BANK_ACC", "ROW_LEN",
           "ROW_START", "M_ROW", "M_SAMPLE", "E_ACTION", "E_SSE_TRUE", "E_SSE_MEAS",
           "E_COUNT", "E_RETURN", "N_EPISODE", "O_REWARD", "O_RMS_TRUE", "O_RMS_MEAS", "N_OUT",
           "FL_TERMINATED", "FL_TRUNCATED"]

# the observation's fixed blocks (3 entries each), then the lookahead and the last action
_OBS = Slots()
OBS_ERROR = _OBS.add(3)
OBS_VEL = _OBS.add(3)
OBS_UBASE = _OBS.add(3)
OBS_DHAT = _OBS.add(3)
OBS_LOOKAHEAD = _OBS.size

# the task's settings (float64, fixed at construction); integers are stored exactly
_CFG = Slots()
CFG_SCALE = _CFG.add(3)  # residual scale [effort units per unit action]
CFG_WEIGHTS = _CFG.add(3)  # reward weights, normalised to sum 1
CFG_ACTION_PENALTY = _CFG.add()  # weight of the squared action in the reward
CFG_BOUND = _CFG.add()  # true-pose error that terminates an episode [m or rad]
CFG_DECIM = _CFG.add()  # plant samples per agent step
CFG_REWARD_TRUE = _CFG.add()  # 1: reward on the true pose, 0: on the measured one
CFG_LOOKAHEAD = _CFG.size  # then n_lookahead: lookahead offsets [plant samples]

# the reference bank (float64, sample-major) and its rows' lengths and metric starts (int64)
(BANK_POS, BANK_VEL, BANK_ACC) = range(3)
(ROW_LEN, ROW_START) = range(2)

# each member's bank row and current plant sample (int64)
(M_ROW, M_SAMPLE) = range(2)

# each member's episode (float64): the last clipped action, then accumulators over the
# agent steps that began on the reference proper
_EP = Slots()
E_ACTION = _EP.add(3)  # the last clipped action
E_SSE_TRUE = _EP.add(3)  # sum of squared true-pose errors [m², rad²]
E_SSE_MEAS = _EP.add(3)  # sum of squared measured-pose errors
E_COUNT = _EP.add()  # plant samples in those sums
E_RETURN = _EP.add()  # sum of the rewards
N_EPISODE = _EP.size

# the step's results (float64), and its flags (bool)
_OUT = Slots()
O_REWARD = _OUT.add()
O_RMS_TRUE = _OUT.add(3)  # the window's RMS true-pose error [m, rad]
O_RMS_MEAS = _OUT.add(3)  # the window's RMS measured-pose error
N_OUT = _OUT.size
(FL_TERMINATED, FL_TRUNCATED) = range(2)


def obs_dim(n_lookahead: int) -> int:
    """Return the observation size for ``n_lookahead`` lookahead samples."""
    return OBS_LOOKAHEAD + 3 * int(n_lookahead) + 3


def lookahead_entry(m: int, axis: int) -> int:
    """Return the entry of lookahead sample ``m`` (0-based) of ``axis``."""
    return OBS_LOOKAHEAD + 3 * int(m) + int(axis)


def prev_action_entry(n_lookahead: int, axis: int) -> int:
    """Return the entry of the previous action of ``axis``."""
    return OBS_LOOKAHEAD + 3 * int(n_lookahead) + int(axis)
