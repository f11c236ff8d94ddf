"""Compiled control laws and the closed-loop kernel (plant and controller in one loop).

One kernel, :func:`closed_loop`, serves every closed-loop use: a whole
reference with every sample recorded (:func:`baselines.simulate`), a batch with
running metrics only (the tuner), and a chunk of ``n`` steps with a held
residual (the Gymnasium env's ``control_decimation``). Controllers are
selected by an integer code, so PID, SMC, SMC-NDO and "none" share the loop.

Packed controller parameters ``cp`` (per plant, ``N_CTRL``):
``[kind, dt, anti_windup]`` then per axis ``kp ki kd lambda_p lambda_i lambda_d
a1 a2 l m c k``. Controller state ``cs`` (per plant, ``N_CSTATE``):
``int_e (3), z (3), d_hat (3), u_base (3), sat_prev``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ztt_env.plant.kernel import FLAG_PROBE, FLAG_SAT, env_view, plant_step
from ztt_env.plant.state import PlantState

__all__ = [
    "KIND_NONE", "KIND_PID", "KIND_SMC", "KIND_SMC_NDO", "N_CTRL", "N_CSTATE", "N_ACC",
    "control_law", "closed_loop",
]

KIND_NONE = 0
KIND_PID = 1
KIND_SMC = 2
KIND_SMC_NDO = 3

C_KIND = 0
C_DT = 1
C_AW = 2
C_AXIS = 3  # start of the per-axis blocks
C_STRIDE = 12
(G_KP, G_KI, G_KD, G_LP, G_LI, G_LD, G_A1, G_A2, G_L, G_M, G_C, G_K) = range(12)
N_CTRL = C_AXIS + 3 * C_STRIDE

S_INT = 0
S_Z = 3
S_DHAT = 6
S_UBASE = 9
S_SATPREV = 12
N_CSTATE = 13

# Running-metric accumulator columns (per plant).
A_SSE_MEAS = 0  # 3 columns: sum of squared measured-pose error
A_SSE_TRUE = 3  # 3: sum of squared true-pose error
A_MAX_MEAS = 6  # 3: max |measured error|
A_MAX_TRUE = 9  # 3: max |true error|
A_SSU = 12  # 3: sum of squared total effort
A_MAXU = 15  # 3: max |total effort|
A_N = 18  # samples accumulated
A_SAT = 19  # saturated samples
A_PROBE = 20  # samples with a probe out of range
A_DIVERGED = 21  # 1 if the true error left the guard (the run stopped there)
N_ACC = 22


@njit(cache=True, inline="always", error_model="numpy")
def control_law(cp: np.ndarray, cs: np.ndarray, ax: int, q: float, qd: float, r: float,
                rd: float, rdd: float) -> float:
    """Return the base effort of one axis and update the integral state.

    Parameters
    ----------
    cp : numpy.ndarray, shape (N_CTRL,)
        Packed controller parameters of one plant.
    cs : numpy.ndarray, shape (N_CSTATE,)
        Controller state of that plant (the integral ``int_e`` is advanced here;
        the NDO's ``z`` is advanced after the plant step by :func:`_ndo_update`).
    ax : int
        Axis index (0 Z, 1 θx, 2 θy).
    q, qd : float
        Measured pose and velocity estimate [m, m/s or rad, rad/s].
    r, rd, rdd : float
        Reference position, velocity and acceleration.

    Returns
    -------
    float
        Effort (effort units) before any residual.
    """
    kind = int(cp[C_KIND])
    if kind == KIND_NONE:
        cs[S_DHAT + ax] = 0.0
        return 0.0
    g = C_AXIS + C_STRIDE * ax
    dt = cp[C_DT]
    e = q - r
    ed = qd - rd
    if kind == KIND_PID:
        if not (cp[C_AW] != 0.0 and cs[S_SATPREV] != 0.0):
            cs[S_INT + ax] += e * dt
        return -(cp[g + G_KP] * e + cp[g + G_KI] * cs[S_INT + ax] + cp[g + G_KD] * ed)
    cs[S_INT + ax] += e * dt
    lp = cp[g + G_LP]
    li = cp[g + G_LI]
    ld = cp[g + G_LD]
    m = cp[g + G_M]
    s = lp * e + li * cs[S_INT + ax] + ld * ed
    u = (cp[g + G_C] * qd + cp[g + G_K] * q + m * rdd - m * (li / ld) * e
         - m * (lp / ld) * ed - cp[g + G_A1] * s - cp[g + G_A2] * math.tanh(s))
    if kind == KIND_SMC_NDO:
        dhat = cs[S_Z + ax] + cp[g + G_L] * qd
        cs[S_DHAT + ax] = dhat
        u -= dhat
    else:
        cs[S_DHAT + ax] = 0.0
    return u


@njit(cache=True, inline="always", error_model="numpy")
def _ndo_update(cp: np.ndarray, cs: np.ndarray, ax: int, q: float, qd: float,
                u: float) -> None:
    """Advance the NDO internal state ``z`` by one sample (forward Euler).

    ``z' = -(l/m) z - (l/m)(l x2) - l f(x) - (l/m) u`` with
    ``f = -(c/m) x2 - (k/m) x1``; ``u`` is the total effort applied.
    """
    g = C_AXIS + C_STRIDE * ax
    lgain = cp[g + G_L]
    m = cp[g + G_M]
    f = -(cp[g + G_C] / m) * qd - (cp[g + G_K] / m) * q
    z = cs[S_Z + ax]
    zdot = -(lgain / m) * z - (lgain / m) * (lgain * qd) - lgain * f - (lgain / m) * u
    cs[S_Z + ax] = z + cp[C_DT] * zdot


@njit(cache=True, inline="always")
def _series_at(a: np.ndarray, i: int, k: int, ax: int) -> float:
    """Entry ``k`` of an ``(n_envs, R, 3)`` input: none (R = 0), held (R = 1) or per sample."""
    r = a.shape[1]
    if r == 0:
        return 0.0
    return a[i, 0 if r == 1 else k, ax]


@njit(cache=True, error_model="numpy")
def closed_loop(pp: np.ndarray, st: PlantState, cp: np.ndarray, cs: np.ndarray,
                ref_pos: np.ndarray, ref_vel: np.ndarray, ref_acc: np.ndarray,
                ref_idx: np.ndarray, k0: np.ndarray, n_steps: int, residual: np.ndarray,
                disturbance: np.ndarray, metric_start: np.ndarray, guard: float, acc: np.ndarray,
                rec_q_true: np.ndarray, rec_q_meas: np.ndarray, rec_u: np.ndarray,
                rec_volts: np.ndarray, rec_flags: np.ndarray, rec_dhat: np.ndarray) -> None:
    """Run plants and controllers of a batch in closed loop for ``n_steps`` samples.

    Parameters
    ----------
    pp : numpy.ndarray, shape (n_envs, N_PARAMS)
        Packed plant parameters.
    st : PlantState
        Plant state, advanced in place.
    cp : numpy.ndarray, shape (n_envs, N_CTRL)
        Packed controller parameters.
    cs : numpy.ndarray, shape (n_envs, N_CSTATE)
        Controller state, advanced in place.
    ref_pos, ref_vel, ref_acc : numpy.ndarray, shape (n_refs, T, 3)
        Reference trajectories (SI). Plant ``i`` follows reference
        ``ref_idx[i]`` from sample ``k0[i]`` on; past ``T`` the last sample is held.
    ref_idx, k0 : numpy.ndarray of int64, shape (n_envs,)
    n_steps : int
        Samples to run.
    residual : numpy.ndarray, shape (n_envs, R, 3)
        Additive effort: ``R == 0`` none, ``R == 1`` held over the chunk,
        ``R == n_steps`` one per sample. The controller knows it (the NDO
        sees the total effort).
    disturbance : numpy.ndarray, shape (n_envs, D, 3)
        Effort added at the plant input that the controller does not know
        (same ``D`` convention as ``residual``).
    metric_start : numpy.ndarray of int64, shape (n_envs,)
        Reference index from which samples enter the running metrics ``acc``.
    guard : float
        A plant whose true error exceeds ``guard`` (or is not finite) stops and
        is marked diverged.
    acc : numpy.ndarray, shape (n_envs, N_ACC)
        Running metrics, accumulated (not reset) here.
    rec_q_true, rec_q_meas, rec_u, rec_volts, rec_dhat : numpy.ndarray
        Shape (n_envs, n_steps, 3) to record every sample, or (n_envs, 0, 3)
        to record nothing. Row ``k`` holds the pose at ``t_k`` and the effort
        over ``[t_k, t_{k+1})``.
    rec_flags : numpy.ndarray of int8, shape (n_envs, n_steps) or (n_envs, 0)
    """
    n = pp.shape[0]
    rec = rec_q_true.shape[1] > 0
    t_ref = ref_pos.shape[1]
    vbuf = np.empty(3)
    ub = np.empty(3)
    la = np.empty(N_ACC)  # local copy of one plant's accumulators
    for i in range(n):
        if acc[i, A_DIVERGED] != 0.0:
            continue
        p = pp[i]
        c = cp[i]
        s = cs[i]
        sv = env_view(st, i)
        rs = st.rng[i]
        qm = sv[5]
        vel = sv[6]
        x = sv[0]
        ri = ref_idx[i]
        for j in range(N_ACC):
            la[j] = acc[i, j]
        for k in range(n_steps):
            kr = k0[i] + k
            if kr >= t_ref:
                kr = t_ref - 1
            for ax in range(3):
                ub[ax] = control_law(c, s, ax, qm[ax], vel[ax], ref_pos[ri, kr, ax],
                                     ref_vel[ri, kr, ax], ref_acc[ri, kr, ax])
                s[S_UBASE + ax] = ub[ax]
            u0 = ub[0] + _series_at(residual, i, k, 0)
            u1 = ub[1] + _series_at(residual, i, k, 1)
            u2 = ub[2] + _series_at(residual, i, k, 2)
            in_win = kr >= metric_start[i]
            if in_win:
                for ax in range(3):
                    em = qm[ax] - ref_pos[ri, kr, ax]
                    et = x[ax] - ref_pos[ri, kr, ax]
                    la[A_SSE_MEAS + ax] += em * em
                    la[A_SSE_TRUE + ax] += et * et
                    la[A_MAX_MEAS + ax] = max(la[A_MAX_MEAS + ax], abs(em))
                    la[A_MAX_TRUE + ax] = max(la[A_MAX_TRUE + ax], abs(et))
                la[A_SSU] += u0 * u0
                la[A_SSU + 1] += u1 * u1
                la[A_SSU + 2] += u2 * u2
                la[A_MAXU] = max(la[A_MAXU], abs(u0))
                la[A_MAXU + 1] = max(la[A_MAXU + 1], abs(u1))
                la[A_MAXU + 2] = max(la[A_MAXU + 2], abs(u2))
                la[A_N] += 1.0
            if rec:
                for ax in range(3):
                    rec_q_true[i, k, ax] = x[ax]
                    rec_q_meas[i, k, ax] = qm[ax]
                    rec_dhat[i, k, ax] = s[S_DHAT + ax]
                rec_u[i, k, 0] = u0
                rec_u[i, k, 1] = u1
                rec_u[i, k, 2] = u2
            q0 = qm[0]
            q1 = qm[1]
            q2 = qm[2]
            v0 = vel[0]
            v1 = vel[1]
            v2 = vel[2]
            f, rs = plant_step(p, sv, rs, u0 + _series_at(disturbance, i, k, 0),
                               u1 + _series_at(disturbance, i, k, 1),
                               u2 + _series_at(disturbance, i, k, 2), vbuf)
            if int(c[C_KIND]) == KIND_SMC_NDO:
                _ndo_update(c, s, 0, q0, v0, u0)
                _ndo_update(c, s, 1, q1, v1, u1)
                _ndo_update(c, s, 2, q2, v2, u2)
            s[S_SATPREV] = 1.0 if (f & FLAG_SAT) else 0.0
            if in_win:
                if f & FLAG_SAT:
                    la[A_SAT] += 1.0
                if f & FLAG_PROBE:
                    la[A_PROBE] += 1.0
            if rec:
                for ax in range(3):
                    rec_volts[i, k, ax] = vbuf[ax]
                rec_flags[i, k] = f
            bad = False
            for ax in range(3):
                if not abs(x[ax] - ref_pos[ri, kr, ax]) <= guard:
                    bad = True
            if bad:
                la[A_DIVERGED] = 1.0
                break
        st.rng[i] = rs
        for j in range(N_ACC):
            acc[i, j] = la[j]
