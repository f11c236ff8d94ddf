"""Compiled per-agent-step kernel of :class:`ztt_env.envs.task.StageTask`.

One call of :func:`task_step` advances every member of the batch by the
decimation window (the closed loop of
:func:`ztt_env.loop.loop_kernels.closed_loop_window` with the action held as
added effort) and writes the reward, the window's RMS errors, the termination and
truncation flags and the next observation into preallocated arrays, so the
env does no per-step numpy work of its own.

Its arguments come in three groups, each a few packed arrays whose slots are
named in :mod:`ztt_env.envs.layout` (as the loop names its own):

- the loop batch's arrays (:class:`ztt_env.loop.LoopBatch`): its members'
  rows, packed plants, the plant state's 8 fields, packed laws, the
  controller state and the running metrics;
- the task's arrays: the reference ``bank`` and its rows (``bank_meta``), each
  member's row and sample (``member``), the ``settings`` and each member's
  ``episode``;
- the step's input and results: ``action``, ``obs``, ``out``, ``flags``.

They stay separate array arguments rather than named tuples: numba's call
costs about 0.1 µs per array argument and several times that per field of a
named tuple, a large part of a single env's step (the plant state's 8 arrays
take 0.64 µs one by one, 1.1 µs as a tuple, more as the named tuple).

The step's parts are small compiled functions a reader can take one at a
time: :func:`first_non_finite`, :func:`hold_action`, :func:`window_errors`,
:func:`add_to_episode`, :func:`step_reward`, :func:`is_terminated` and
:func:`observe_into`.

Like the loop, this module is a template: it imports the zero law's loop, and
:func:`ztt_env.loop.codegen.specialise` writes the copy that imports the
base controller's (:attr:`ztt_env.envs.task.StageTask.kernel`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ztt_env.envs.layout import (
    BANK_ACC,
    BANK_POS,
    BANK_VEL,
    CFG_ACTION_PENALTY,
    CFG_BOUND,
    CFG_DECIM,
    CFG_LOOKAHEAD,
    CFG_REWARD_TRUE,
    CFG_SCALE,
    CFG_WEIGHTS,
    E_ACTION,
    E_COUNT,
    E_RETURN,
    E_SSE_MEAS,
    E_SSE_TRUE,
    FL_TERMINATED,
    FL_TRUNCATED,
    M_ROW,
    M_SAMPLE,
    O_REWARD,
    O_RMS_MEAS,
    O_RMS_TRUE,
    OBS_DHAT,
    OBS_ERROR,
    OBS_LOOKAHEAD,
    OBS_UBASE,
    OBS_VEL,
    ROW_LEN,
    ROW_START,
)
from ztt_env.loop import kernels as K
from ztt_env.loop.features import EFFORT_SCALE, ERROR_SCALE, LOOKAHEAD_SCALE, VEL_SCALE
from ztt_env.loop.loop_kernels import closed_loop_window
from ztt_env.plant.state import PlantState

__all__ = ["ERROR_SCALE", "VEL_SCALE", "EFFORT_SCALE", "TERMINATION_PENALTY", "task_step",
           "observe_into", "first_non_finite", "hold_action", "window_errors",
           "add_to_episode", "step_reward", "is_terminated"]

#: Reward subtracted on the step an episode terminates.
TERMINATION_PENALTY = 100.0

_INV_ES2 = 1.0 / ERROR_SCALE**2
_AMP = LOOKAHEAD_SCALE
_INV_ES = 1.0 / ERROR_SCALE
_INV_VS = 1.0 / VEL_SCALE
_INV_EF = 1.0 / EFFORT_SCALE
_INV_AMP = 1.0 / _AMP


@njit(cache=True, error_model="numpy")
def observe_into(obs: np.ndarray, q_meas: np.ndarray, vel: np.ndarray, cs: np.ndarray,
                 bank: np.ndarray, bank_meta: np.ndarray, member: np.ndarray,
                 settings: np.ndarray, episode: np.ndarray) -> None:
    """Write the observation of every member into ``obs``.

    Parameters
    ----------
    obs : numpy.ndarray of float32, shape (n, obs_dim)
        Receives ``[(q_meas - r) / ERROR_SCALE, vel / VEL_SCALE,
        u_base / EFFORT_SCALE, d_hat / EFFORT_SCALE, lookahead / amplitude,
        previous action]`` per member (:mod:`ztt_env.envs.layout`; ``d_hat``
        is 0 for a base without a disturbance estimate).
    q_meas, vel : numpy.ndarray, shape (n, 3)
        Measured pose [m, rad] and velocity estimate [m/s, rad/s] of the batch.
    cs : numpy.ndarray, shape (n, >= S_LAW)
        Controller state (its header: the base effort and disturbance estimate).
    bank : numpy.ndarray, shape (3, T, n_rows, 3)
        Reference bank (SI), sample-major; only its positions are read.
    bank_meta : numpy.ndarray of int64, shape (2, n_rows)
        Length (``ROW_LEN``) of each bank row [samples].
    member : numpy.ndarray of int64, shape (2, n)
        Each member's bank row (``M_ROW``) and current sample (``M_SAMPLE``).
    settings : numpy.ndarray, shape (CFG_LOOKAHEAD + n_lookahead,)
        The task's settings; the lookahead offsets [samples] are read.
    episode : numpy.ndarray, shape (n, N_EPISODE)
        Each member's episode; the last clipped action (``E_ACTION``) is read.
    """
    n = obs.shape[0]
    n_la = settings.shape[0] - CFG_LOOKAHEAD
    bank_len = bank_meta[ROW_LEN]
    for i in range(n):
        ri = member[M_ROW, i]
        last = bank_len[ri] - 1
        kk = min(member[M_SAMPLE, i], last)
        r0 = bank[BANK_POS, kk, ri, 0]
        r1 = bank[BANK_POS, kk, ri, 1]
        r2 = bank[BANK_POS, kk, ri, 2]
        obs[i, OBS_ERROR] = (q_meas[i, 0] - r0) * _INV_ES[0]
        obs[i, OBS_ERROR + 1] = (q_meas[i, 1] - r1) * _INV_ES[1]
        obs[i, OBS_ERROR + 2] = (q_meas[i, 2] - r2) * _INV_ES[2]
        for j in range(3):
            obs[i, OBS_VEL + j] = vel[i, j] * _INV_VS[j]
            obs[i, OBS_UBASE + j] = cs[i, K.S_UBASE + j] * _INV_EF[j]
            obs[i, OBS_DHAT + j] = cs[i, K.S_DHAT + j] * _INV_EF[j]  # 0 without an estimate
        o = OBS_LOOKAHEAD
        for m in range(n_la):
            idx = min(kk + int(settings[CFG_LOOKAHEAD + m]), last)
            obs[i, o] = (bank[BANK_POS, idx, ri, 0] - r0) * _INV_AMP[0]
            obs[i, o + 1] = (bank[BANK_POS, idx, ri, 1] - r1) * _INV_AMP[1]
            obs[i, o + 2] = (bank[BANK_POS, idx, ri, 2] - r2) * _INV_AMP[2]
            o += 3
        for j in range(3):
            obs[i, o + j] = episode[i, E_ACTION + j]


@njit(cache=True)
def first_non_finite(action: np.ndarray) -> int:
    """Return the flat index of the first non-finite entry of ``action`` (n, 3), else -1."""
    for i in range(action.shape[0]):
        for j in range(3):
            if not np.isfinite(action[i, j]):
                return 3 * i + j
    return -1


@njit(cache=True, error_model="numpy", inline="always")
def hold_action(action: np.ndarray, settings: np.ndarray, episode: np.ndarray,
                residual: np.ndarray) -> None:
    """Clip the actions to [-1, 1], keep them as the last action and scale them to efforts.

    Parameters
    ----------
    action : numpy.ndarray, shape (n, 3)
        Finite actions.
    settings : numpy.ndarray
        The task's settings; the residual scale (``CFG_SCALE``, 3) [effort
        units per unit action] is read.
    episode : numpy.ndarray, shape (n, N_EPISODE)
        Receives the clipped action (``E_ACTION``).
    residual : numpy.ndarray, shape (n, 1, 3)
        Receives the residual effort held over the window [effort units].
    """
    for i in range(action.shape[0]):
        for j in range(3):
            a = action[i, j]
            a = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)
            episode[i, E_ACTION + j] = a
            residual[i, 0, j] = a * settings[CFG_SCALE + j]


@njit(cache=True, error_model="numpy", inline="always")
def window_errors(acc: np.ndarray, i: int, err_ms: np.ndarray, out: np.ndarray) -> None:
    """Mean squared and RMS errors of member ``i``'s window, from its running metrics.

    Parameters
    ----------
    acc : numpy.ndarray, shape (n, N_ACC)
        The window's running metrics (:data:`ztt_env.loop.kernels.A_SSE_TRUE`, ...).
    i : int
        Member.
    err_ms : numpy.ndarray, shape (6,)
        Receives the mean squared errors, true (0:3) and measured (3:6) [m², rad²].
    out : numpy.ndarray, shape (n, N_OUT)
        Receives their square roots (``O_RMS_TRUE``, ``O_RMS_MEAS``) [m, rad].
    """
    inv_cnt = 1.0 / max(acc[i, K.A_N], 1.0)
    for j in range(3):
        err_ms[j] = acc[i, K.A_SSE_TRUE + j] * inv_cnt
        err_ms[3 + j] = acc[i, K.A_SSE_MEAS + j] * inv_cnt
        out[i, O_RMS_TRUE + j] = np.sqrt(err_ms[j])
        out[i, O_RMS_MEAS + j] = np.sqrt(err_ms[3 + j])


@njit(cache=True, error_model="numpy", inline="always")
def add_to_episode(acc: np.ndarray, i: int, episode: np.ndarray) -> None:
    """Add member ``i``'s window (its squared-error sums and count) to its episode sums."""
    for j in range(3):
        episode[i, E_SSE_TRUE + j] += acc[i, K.A_SSE_TRUE + j]
        episode[i, E_SSE_MEAS + j] += acc[i, K.A_SSE_MEAS + j]
    episode[i, E_COUNT] += acc[i, K.A_N]


@njit(cache=True, inline="always")
def is_terminated(acc: np.ndarray, i: int) -> bool:
    """Return whether member ``i``'s window ended its episode: diverged, or a probe out of range."""
    return acc[i, K.A_DIVERGED] != 0.0 or acc[i, K.A_PROBE] > 0


@njit(cache=True, error_model="numpy", inline="always")
def step_reward(err_ms: np.ndarray, settings: np.ndarray, episode: np.ndarray, i: int,
                terminated: bool) -> float:
    """Return member ``i``'s reward for the window.

    ``-Σ w_j e_j² / ERROR_SCALE_j² - action_penalty · |a|²`` with ``e²`` the
    window's mean squared error of the pose the settings name (true or
    measured) and ``a`` the clipped action, minus ``TERMINATION_PENALTY`` on
    the step the episode terminates.

    Parameters
    ----------
    err_ms : numpy.ndarray, shape (6,)
        The window's mean squared errors, true (0:3) and measured (3:6)
        (:func:`window_errors`).
    settings : numpy.ndarray
        The task's settings (weights, action penalty, reward pose).
    episode : numpy.ndarray, shape (n, N_EPISODE)
        Each member's episode; its clipped action is read.
    i : int
        Member.
    terminated : bool
        Whether the window ended the episode.
    """
    o = 0 if settings[CFG_REWARD_TRUE] != 0.0 else 3
    w = CFG_WEIGHTS
    r = -((err_ms[o] * _INV_ES2[0] * settings[w] + err_ms[o + 1] * _INV_ES2[1] * settings[w + 1])
          + err_ms[o + 2] * _INV_ES2[2] * settings[w + 2])
    a0 = episode[i, E_ACTION]
    a1 = episode[i, E_ACTION + 1]
    a2 = episode[i, E_ACTION + 2]
    r -= settings[CFG_ACTION_PENALTY] * ((a0 * a0 + a1 * a1) + a2 * a2)
    if terminated:
        r = r - TERMINATION_PENALTY
    return r


@njit(cache=True, error_model="numpy")
def task_step(idx: np.ndarray, pp: np.ndarray, x: np.ndarray, xdot: np.ndarray, v: np.ndarray,
              v_lag: np.ndarray, h: np.ndarray, q_meas: np.ndarray, vel: np.ndarray,
              rng: np.ndarray, cp: np.ndarray, cs: np.ndarray, acc: np.ndarray,
              bank: np.ndarray, bank_meta: np.ndarray, member: np.ndarray,
              settings: np.ndarray, episode: np.ndarray,
              action: np.ndarray, obs: np.ndarray, out: np.ndarray, flags: np.ndarray) -> int:
    """Advance every member by one agent step and write its results.

    Parameters
    ----------
    idx : numpy.ndarray of int64, shape (n,)
        The members' rows (all of them: the env's batch runs one law).
    pp, x, xdot, v, v_lag, h, q_meas, vel, rng, cp, cs, acc : numpy.ndarray
        The loop batch's arrays (:class:`ztt_env.loop.LoopBatch`), advanced
        in place: packed plant parameters (n, N_PARAMS), the fields of its
        :class:`~ztt_env.plant.state.PlantState` one by one, the packed law
        (n, its N_PARAMS), the controller state (n, S_LAW + its N_STATE) and
        the running metrics (n, N_ACC), which receive the window's.
    bank : numpy.ndarray, shape (3, T, n_rows, 3)
        Reference bank (SI): positions, velocities, accelerations, sample-major.
    bank_meta : numpy.ndarray of int64, shape (2, n_rows)
        Length and metric start of each row [samples] (``ROW_LEN``, ``ROW_START``).
    member : numpy.ndarray of int64, shape (2, n)
        Each member's bank row and current sample (``M_ROW``, ``M_SAMPLE``); the
        sample is advanced by the decimation.
    settings : numpy.ndarray, shape (CFG_LOOKAHEAD + n_lookahead,)
        The task's settings (``CFG_*`` of :mod:`ztt_env.envs.layout`).
    episode : numpy.ndarray, shape (n, N_EPISODE)
        Each member's episode (``E_*``): receives the clipped action; the
        window's squared errors and count are added if the window began on the
        reference proper, the reward always.
    action : numpy.ndarray, shape (n, 3)
        Actions; clipped to [-1, 1].
    obs : numpy.ndarray of float32, shape (n, obs_dim)
        Receives the observation after the step.
    out : numpy.ndarray, shape (n, N_OUT)
        Receives the reward and the window's RMS tracking errors, true and
        measured [m, rad] (``O_*``).
    flags : numpy.ndarray of bool, shape (n, 2)
        Receives terminated and truncated (``FL_TERMINATED``, ``FL_TRUNCATED``).

    Returns
    -------
    int
        The flat index of the first non-finite action (nothing is advanced
        then); else -2 if some member terminated or was truncated, -1 if none.
    """
    bad = first_non_finite(action)
    if bad >= 0:
        return bad
    n = action.shape[0]
    residual = np.empty((n, 1, 3))
    hold_action(action, settings, episode, residual)
    decim = int(settings[CFG_DECIM])
    bank_pos = bank[BANK_POS].transpose((1, 0, 2))  # (n_rows, T, 3) views of the bank
    bank_vel = bank[BANK_VEL].transpose((1, 0, 2))
    bank_acc = bank[BANK_ACC].transpose((1, 0, 2))
    ref_idx = member[M_ROW]
    k = member[M_SAMPLE]
    acc[:] = 0.0
    pst = PlantState(x, xdot, v, v_lag, h, q_meas, vel, rng)
    closed_loop_window(idx, pp, pst, cp, cs, bank_pos, bank_vel, bank_acc, ref_idx, k, decim,
                       residual, settings[CFG_BOUND], acc)
    bank_len = bank_meta[ROW_LEN]
    bank_start = bank_meta[ROW_START]
    err_ms = np.empty(6)
    ended = -1
    for i in range(n):
        ri = ref_idx[i]
        window_errors(acc, i, err_ms, out)
        if k[i] >= bank_start[ri]:  # the window began on the reference proper
            add_to_episode(acc, i, episode)
        k[i] += decim
        term = is_terminated(acc, i)
        r = step_reward(err_ms, settings, episode, i, term)
        trunc = (not term) and k[i] >= bank_len[ri] - 1
        flags[i, FL_TERMINATED] = term
        flags[i, FL_TRUNCATED] = trunc
        episode[i, E_RETURN] += r
        out[i, O_REWARD] = r
        if term or trunc:
            ended = -2
    observe_into(obs, q_meas, vel, cs, bank, bank_meta, member, settings, episode)
    return ended
