"""Compiled per-agent-step kernel of :class:`ztt_env.envs.task.StageTask`.

One call advances every member of the batch by the decimation window (the
closed loop of :func:`baselines.kernels.closed_loop` with the action held as
residual) and writes the reward, the window's mean squared errors, the
termination and truncation flags and the next observation into preallocated
arrays, so the env does no per-step numpy work of its own. The arithmetic is
the one the numpy version did, in the same order, so the numbers are the same.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from baselines import kernels as K
from ztt_env.plant.state import PlantState
from ztt_env.references import DEFAULT_AMPLITUDE

__all__ = ["ERROR_SCALE", "VEL_SCALE", "EFFORT_SCALE", "TERMINATION_PENALTY", "task_step",
           "observe_into"]

#: Normalisation of tracking errors in observation and reward [m, rad, rad].
ERROR_SCALE = np.array([1e-7, 1e-6, 1e-6])
#: Normalisation of velocities [m/s, rad/s].
VEL_SCALE = np.array([1e-4, 2e-3, 1e-3])
#: Normalisation of efforts and of the NDO estimate [effort units].
EFFORT_SCALE = np.array([20.0, 20.0, 20.0])
#: Reward subtracted on the step an episode terminates.
TERMINATION_PENALTY = 100.0

_INV_ES2 = 1.0 / ERROR_SCALE**2
_AMP = np.asarray(DEFAULT_AMPLITUDE, dtype=np.float64).copy()
_INV_ES = 1.0 / ERROR_SCALE
_INV_VS = 1.0 / VEL_SCALE
_INV_EF = 1.0 / EFFORT_SCALE
_INV_AMP = 1.0 / _AMP


@njit(cache=True, error_model="numpy")
def observe_into(obs: np.ndarray, st: PlantState, cs: np.ndarray, bank_pos: np.ndarray,
                 bank_len: np.ndarray, ref_idx: np.ndarray, k: np.ndarray,
                 la_offsets: np.ndarray, has_ndo: bool, prev_action: np.ndarray) -> None:
    """Write the observation of every member into ``obs``.

    Parameters
    ----------
    obs : numpy.ndarray of float32, shape (n, obs_dim)
        Receives ``[(q_meas - r) / ERROR_SCALE, vel / VEL_SCALE,
        u_base / EFFORT_SCALE, (d_hat / EFFORT_SCALE), lookahead / amplitude,
        previous action]`` per member (see :class:`ztt_env.envs.ZTTStageEnv`).
    st : PlantState
        Plant state of the batch.
    cs : numpy.ndarray, shape (n, N_CSTATE)
        Controller state (base effort and NDO estimate).
    bank_pos : numpy.ndarray, shape (n_refs, T, 3)
        Reference bank positions [m, rad].
    bank_len, ref_idx, k : numpy.ndarray of int64, shape (n_refs,), (n,), (n,)
        Reference lengths, each member's reference and its current sample.
    la_offsets : numpy.ndarray of int64, shape (n_lookahead,)
        Lookahead offsets [samples].
    has_ndo : bool
        Whether the NDO estimate is part of the observation.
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
        obs[i, 0] = (st.q_meas[i, 0] - r0) * _INV_ES[0]
        obs[i, 1] = (st.q_meas[i, 1] - r1) * _INV_ES[1]
        obs[i, 2] = (st.q_meas[i, 2] - r2) * _INV_ES[2]
        for j in range(3):
            obs[i, 3 + j] = st.vel[i, j] * _INV_VS[j]
            obs[i, 6 + j] = cs[i, K.S_UBASE + j] * _INV_EF[j]
        o = 9
        if has_ndo:
            for j in range(3):
                obs[i, 9 + j] = cs[i, K.S_DHAT + j] * _INV_EF[j]
            o = 12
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
              rng: np.ndarray, cp: np.ndarray, cs: np.ndarray, acc: np.ndarray,
              bank_pos: np.ndarray, bank_vel: np.ndarray, bank_acc: np.ndarray,
              bank_len: np.ndarray, bank_start: np.ndarray, ref_idx: np.ndarray,
              k: np.ndarray, decim: int, action: np.ndarray, cfg: np.ndarray,
              residual: np.ndarray, reward_true: bool, la_offsets: np.ndarray, has_ndo: bool,
              prev_action: np.ndarray, ep_sse: np.ndarray, ep_count: np.ndarray,
              ep_return: np.ndarray, obs: np.ndarray, reward: np.ndarray,
              terminated: np.ndarray, truncated: np.ndarray, err_rms: np.ndarray) -> int:
    """Advance every member by one agent step and write its results.

    Parameters
    ----------
    pp : numpy.ndarray, shape (n, N_PARAMS)
        Packed plant parameters.
    x, xdot, v, v_lag, h, q_meas, vel, rng : numpy.ndarray
        The fields of the batch's :class:`~ztt_env.plant.state.PlantState`
        (passed one by one: cheaper to hand over than the named tuple).
    cp, cs, acc : numpy.ndarray, shape (n, N_CTRL), (n, N_CSTATE), (n, N_ACC)
        Packed controller parameters, controller state and accumulators.
    bank_pos, bank_vel, bank_acc : numpy.ndarray, shape (n_refs, T, 3)
        Reference bank (SI).
    bank_len, bank_start : numpy.ndarray of int64, shape (n_refs,)
        Length and metric start of each reference [samples].
    ref_idx, k : numpy.ndarray of int64, shape (n,)
        Each member's reference and current sample (``k`` is advanced by ``decim``).
    decim : int
        Plant samples per agent step.
    action : numpy.ndarray, shape (n, 3)
        Actions; clipped to [-1, 1] and scaled into ``residual`` (n, 1, 3).
    cfg : numpy.ndarray, shape (8,)
        ``[residual_scale (3) [effort units], normalised reward weights (3),
        action_penalty, error_bound [m or rad]]``.
    reward_true : bool
        Reward on the true pose's error (else the measured one's).
    la_offsets, has_ndo
        Observation layout (:func:`observe_into`).
    prev_action : numpy.ndarray, shape (n, 3)
        Receives the clipped action.
    ep_sse, ep_count, ep_return : numpy.ndarray, shape (n, 6), (n,), (n,)
        Episode sums of squared errors (true 0:3, measured 3:6) over the
        reference proper, their sample count, and the return; accumulated.
    obs : numpy.ndarray of float32, shape (n, obs_dim)
        Receives the observation after the step.
    reward : numpy.ndarray, shape (n,)
    terminated, truncated : numpy.ndarray of bool, shape (n,)
    err_rms : numpy.ndarray, shape (n, 6)
        Receive reward, flags and the window's RMS tracking errors, true
        (0:3) and measured (3:6) [m, rad].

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
    acc[:] = 0.0
    st = PlantState(x, xdot, v, v_lag, h, q_meas, vel, rng)
    empty3 = np.zeros((n, 0, 3))
    K.closed_loop(pp, st, cp, cs, bank_pos, bank_vel, bank_acc, ref_idx, k, decim, residual,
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
            err_rms[i, j] = np.sqrt(err_ms[j])
            err_rms[i, 3 + j] = np.sqrt(err_ms[3 + j])
            if in_win:
                ep_sse[i, j] += t
                ep_sse[i, 3 + j] += m
        if in_win:
            ep_count[i] += acc[i, K.A_N]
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
        terminated[i] = term
        truncated[i] = (not term) and k[i] >= bank_len[ri] - 1
        ep_return[i] += r
        reward[i] = r
        if terminated[i] or truncated[i]:
            ended = -2
    observe_into(obs, st, cs, bank_pos, bank_len, ref_idx, k, la_offsets, has_ndo,
                 prev_action)
    return ended
