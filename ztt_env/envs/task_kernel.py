"""Compiled per-agent-step kernel of :class:`ztt_env.envs.task.StageTask`.

One call advances every member of the batch by the decimation window (the
closed loop of :func:`ztt_env.loop.kernels.closed_loop` with the action held as
residual) and writes the reward, the window's RMS errors, the termination and
truncation flags and the next observation into preallocated arrays, so the
env does no per-step numpy work of its own. Its arguments are grouped into a
few arrays (bank, per-member indices, episode accumulators, outputs): numba's
call costs about 0.1 µs per array argument, a large part of a single env's
step. The plant state's 8 arrays stay separate arguments (numba takes them in
0.64 µs one by one, 1.1 µs as a tuple, more as the named tuple).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ztt_env.envs.layout import (
    L_DECIM,
    L_LOOKAHEAD,
    L_REWARD_TRUE,
    OBS_DHAT,
    OBS_ERROR,
    OBS_LOOKAHEAD,
    OBS_UBASE,
    OBS_VEL,
)
from ztt_env.loop import kernels as K
from ztt_env.loop.features import EFFORT_SCALE, ERROR_SCALE, LOOKAHEAD_SCALE, VEL_SCALE
from ztt_env.plant.state import PlantState

__all__ = ["ERROR_SCALE", "VEL_SCALE", "EFFORT_SCALE", "TERMINATION_PENALTY", "task_step",
           "observe_into"]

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
                 bank_pos: np.ndarray, bank_len: np.ndarray, ref_idx: np.ndarray,
                 k: np.ndarray, la_offsets: np.ndarray, prev_action: np.ndarray) -> None:
    """Write the observation of every member into ``obs``.

    Parameters
    ----------
    obs : numpy.ndarray of float32, shape (n, obs_dim)
        Receives ``[(q_meas - r) / ERROR_SCALE, vel / VEL_SCALE,
        u_base / EFFORT_SCALE, d_hat / EFFORT_SCALE, lookahead / amplitude,
        previous action]`` per member (:mod:`ztt_env.envs.layout`; ``d_hat``
        is 0 for a base without an NDO).
    q_meas, vel : numpy.ndarray, shape (n, 3)
        Measured pose [m, rad] and velocity estimate [m/s, rad/s] of the batch.
    cs : numpy.ndarray, shape (n, N_CSTATE)
        Controller state (base effort and NDO estimate).
    bank_pos : numpy.ndarray, shape (n_rows, T, 3)
        Reference bank positions [m, rad].
    bank_len, ref_idx, k : numpy.ndarray of int64, shape (n_rows,), (n,), (n,)
        Reference lengths, each member's bank row and its current sample.
    la_offsets : numpy.ndarray of int64, shape (n_lookahead,)
        Lookahead offsets [samples].
    prev_action : numpy.ndarray, shape (n, 3)
        The last (clipped) action.
    """
    n = obs.shape[0]
    n_la = la_offsets.shape[0]
    for i in range(n):
        ri = ref_idx[i]
        last = bank_len[ri] - 1
        kk = min(k[i], last)
        r0 = bank_pos[ri, kk, 0]
        r1 = bank_pos[ri, kk, 1]
        r2 = bank_pos[ri, kk, 2]
        obs[i, OBS_ERROR] = (q_meas[i, 0] - r0) * _INV_ES[0]
        obs[i, OBS_ERROR + 1] = (q_meas[i, 1] - r1) * _INV_ES[1]
        obs[i, OBS_ERROR + 2] = (q_meas[i, 2] - r2) * _INV_ES[2]
        for j in range(3):
            obs[i, OBS_VEL + j] = vel[i, j] * _INV_VS[j]
            obs[i, OBS_UBASE + j] = cs[i, K.S_UBASE + j] * _INV_EF[j]
            obs[i, OBS_DHAT + j] = cs[i, K.S_DHAT + j] * _INV_EF[j]  # 0 without an NDO
        o = OBS_LOOKAHEAD
        for m in range(n_la):
            idx = min(kk + la_offsets[m], last)
            obs[i, o] = (bank_pos[ri, idx, 0] - r0) * _INV_AMP[0]
            obs[i, o + 1] = (bank_pos[ri, idx, 1] - r1) * _INV_AMP[1]
            obs[i, o + 2] = (bank_pos[ri, idx, 2] - r2) * _INV_AMP[2]
            o += 3
        for j in range(3):
            obs[i, o + j] = prev_action[i, j]


@njit(cache=True, error_model="numpy")
def task_step(pp: np.ndarray, x: np.ndarray, xdot: np.ndarray, v: np.ndarray,
              v_lag: np.ndarray, h: np.ndarray, q_meas: np.ndarray, vel: np.ndarray,
              rng: np.ndarray, cp: np.ndarray, rp: np.ndarray, cs: np.ndarray,
              acc: np.ndarray,
              bank: np.ndarray, bank_meta: np.ndarray, member: np.ndarray,
              action: np.ndarray, cfg: np.ndarray, layout: np.ndarray, residual: np.ndarray,
              prev_action: np.ndarray, ep: np.ndarray, obs: np.ndarray, out: np.ndarray,
              flags: np.ndarray) -> int:
    """Advance every member by one agent step and write its results.

    Parameters
    ----------
    pp : numpy.ndarray, shape (n, N_PARAMS)
        Packed plant parameters.
    x, xdot, v, v_lag, h, q_meas, vel, rng : numpy.ndarray
        The fields of the batch's :class:`~ztt_env.plant.state.PlantState`,
        one by one (see the module docstring).
    cp, rp, cs, acc : numpy.ndarray, shape (n, N_CTRL), (n, N_RES), (n, N_CSTATE), (n, N_ACC)
        Packed controller parameters and linear residual laws, controller state
        and accumulators.
    bank : numpy.ndarray, shape (3, T, n_rows, 3)
        Reference bank (SI): positions, velocities, accelerations, sample-major.
    bank_meta : numpy.ndarray of int64, shape (2, n_rows)
        Length and metric start of each row [samples].
    member : numpy.ndarray of int64, shape (2, n)
        Each member's bank row and current sample (the sample is advanced by
        the decimation).
    action : numpy.ndarray, shape (n, 3)
        Actions; clipped to [-1, 1] and scaled into ``residual`` (n, 1, 3).
    cfg : numpy.ndarray, shape (8,)
        ``[residual_scale (3) [effort units], normalised reward weights (3),
        action_penalty, error_bound [m or rad]]``.
    layout : numpy.ndarray of int64, shape (3 + n_lookahead,)
        ``[decimation (plant samples per agent step), reward on the true pose
        (1) or the measured one (0), NDO estimate observed (1/0), lookahead
        offsets [samples]...]``.
    prev_action : numpy.ndarray, shape (n, 3)
        Receives the clipped action.
    ep : numpy.ndarray, shape (n, 8)
        Episode accumulators, added to: sums of squared errors over the
        reference proper (true 0:3, measured 3:6), their sample count (6)
        and the return (7).
    obs : numpy.ndarray of float32, shape (n, obs_dim)
        Receives the observation after the step.
    out : numpy.ndarray, shape (n, 7)
        Receives the reward (0) and the window's RMS tracking errors, true
        (1:4) and measured (4:7) [m, rad].
    flags : numpy.ndarray of bool, shape (n, 2)
        Receives terminated (0) and truncated (1).

    Returns
    -------
    int
        The flat index of the first non-finite action (nothing is advanced
        then); else -2 if some member terminated or was truncated, -1 if none.
    """
    n = action.shape[0]
    for i in range(n):
        for j in range(3):
            if not np.isfinite(action[i, j]):
                return 3 * i + j
    for i in range(n):
        for j in range(3):
            a = action[i, j]
            a = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)
            prev_action[i, j] = a
            residual[i, 0, j] = a * cfg[j]
    decim = layout[L_DECIM]
    reward_true = layout[L_REWARD_TRUE] != 0
    la_offsets = layout[L_LOOKAHEAD:]
    bank_pos = bank[0].transpose((1, 0, 2))  # (n_rows, T, 3) views of the sample-major bank
    bank_vel = bank[1].transpose((1, 0, 2))
    bank_acc = bank[2].transpose((1, 0, 2))
    bank_len = bank_meta[0]
    bank_start = bank_meta[1]
    ref_idx = member[0]
    k = member[1]
    acc[:] = 0.0
    pst = PlantState(x, xdot, v, v_lag, h, q_meas, vel, rng)
    empty3 = np.zeros((n, 0, 3))
    K.closed_loop(pp, pst, cp, rp, cs, bank_pos, bank_vel, bank_acc, ref_idx, k, decim, residual,
                  empty3, np.zeros(n, dtype=np.int64), cfg[7], acc, empty3, empty3, empty3,
                  empty3, np.zeros((n, 0), dtype=np.int8), empty3)
    weights = cfg[3:6]
    err_ms = np.empty(6)
    ended = -1
    action_penalty = cfg[6]
    for i in range(n):
        inv_cnt = 1.0 / max(acc[i, K.A_N], 1.0)
        ri = ref_idx[i]
        in_win = k[i] >= bank_start[ri]
        for j in range(3):
            t = acc[i, K.A_SSE_TRUE + j]
            m = acc[i, K.A_SSE_MEAS + j]
            err_ms[j] = t * inv_cnt
            err_ms[3 + j] = m * inv_cnt
            out[i, 1 + j] = np.sqrt(err_ms[j])
            out[i, 4 + j] = np.sqrt(err_ms[3 + j])
            if in_win:
                ep[i, j] += t
                ep[i, 3 + j] += m
        if in_win:
            ep[i, 6] += acc[i, K.A_N]
        k[i] += decim
        o = 0 if reward_true else 3
        r = -((err_ms[o] * _INV_ES2[0] * weights[0] + err_ms[o + 1] * _INV_ES2[1] * weights[1])
              + err_ms[o + 2] * _INV_ES2[2] * weights[2])
        a0 = prev_action[i, 0]
        a1 = prev_action[i, 1]
        a2 = prev_action[i, 2]
        r -= action_penalty * ((a0 * a0 + a1 * a1) + a2 * a2)
        term = acc[i, K.A_DIVERGED] != 0.0 or acc[i, K.A_PROBE] > 0
        if term:
            r = r - TERMINATION_PENALTY
        trunc = (not term) and k[i] >= bank_len[ri] - 1
        flags[i, 0] = term
        flags[i, 1] = trunc
        ep[i, 7] += r
        out[i, 0] = r
        if term or trunc:
            ended = -2
    observe_into(obs, q_meas, vel, cs, bank_pos, bank_len, ref_idx, k, la_offsets, prev_action)
    return ended
