"""Compiled plant chain: one step, a measurement and a whole open-loop run.

The chain of docs/model.md §2, for plant ``i`` of a batch:

1. voltages ``v = v_bias + A u`` (optional first-order lag), clipped to
   ``[v_min, v_max]`` (flag ``FLAG_SAT``);
2. Bouc–Wen per actuator, stroke ``δ = d_p (v - v_bias - h) / ρ``;
3. quasi-static pose ``q_s = J_true δ``;
4. exact ZOH modal dynamics per axis;
5. three probe gaps with white noise, clip to the range (flag ``FLAG_PROBE``),
   ADC rounding, pose reconstruction;
6. velocity estimate: backward difference through a first-order low-pass.

Timing convention (python-control's): row ``k`` of every output holds the pose
at ``t_k = k dt`` and the effort applied over ``[t_k, t_{k+1})``; the state
then advances to ``t_{k+1}``. The functions here are the building blocks the
closed-loop kernels of :mod:`ztt_env.loop.loop_kernels` call in the same compiled loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ztt_env.flags import FLAG_PROBE, FLAG_SAT
from ztt_env.plant import packing as P
from ztt_env.plant.rng import normal
from ztt_env.plant.state import PlantState

if P.N_PARAMS != 78:  # params_tuple lists every entry of the packed row
    raise ImportError("ztt_env.plant.kernel.params_tuple is out of date with packing.N_PARAMS")

__all__ = ["FLAG_SAT", "FLAG_PROBE", "env_view", "measure", "reset_plant",
           "load_state", "store_state", "params_tuple", "params_row", "step_core",
           "measure_core", "run_open_loop_final", "run_open_loop", "run_open_loop_pose",
           "bouc_wen_step"]



@njit(cache=True, error_model="numpy")
def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True, inline="always")
def env_view(st: PlantState, i: int) -> tuple:
    """Return the row views of plant ``i``: ``(x, xdot, v, v_lag, h, q_meas, vel)``.

    Each is a 1-D view (length 3) into the batch arrays, so the
    compiled step works on one plant without re-indexing the batch every sample.
    """
    return (st.x[i], st.xdot[i], st.v[i], st.v_lag[i], st.h[i], st.q_meas[i], st.vel[i])


# --------------------------------------------------------------------------- scalar core
# The compiled loops keep one plant's state in a flat tuple of 21 floats
#   (x0, x1, x2, xd0, xd1, xd2, v0, v1, v2, vl0, vl1, vl2, h0, h1, h2,
#    qm0, qm1, qm2, w0, w1, w2)
# (true pose, its rate, amplifier output, lag state, Bouc–Wen variable,
# measured pose, velocity estimate), so the state stays in registers over a
# run and is written back to the :class:`PlantState` arrays once.


@njit(cache=True, inline="always")
def params_tuple(p: np.ndarray) -> tuple:
    """Return the packed parameter row ``p`` (shape (N_PARAMS,)) as a tuple of floats.

    The scalar core takes its parameters as this tuple: a value, so the
    compiled loops keep it in registers or on the stack, with no reference
    counting and no reloads after stores to the output arrays.
    """
    return (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7],
            p[8], p[9], p[10], p[11], p[12], p[13], p[14], p[15],
            p[16], p[17], p[18], p[19], p[20], p[21], p[22], p[23],
            p[24], p[25], p[26], p[27], p[28], p[29], p[30], p[31],
            p[32], p[33], p[34], p[35], p[36], p[37], p[38], p[39],
            p[40], p[41], p[42], p[43], p[44], p[45], p[46], p[47],
            p[48], p[49], p[50], p[51], p[52], p[53], p[54], p[55],
            p[56], p[57], p[58], p[59], p[60], p[61], p[62], p[63],
            p[64], p[65], p[66], p[67], p[68], p[69], p[70], p[71],
            p[72], p[73], p[74], p[75], p[76], p[77])


@njit(cache=True, inline="always")
def params_row(pp: np.ndarray, i: int) -> tuple:
    """Return row ``i`` of a packed batch ``pp`` (n, N_PARAMS) as :func:`params_tuple` does.

    Indexes the 2-D array directly (no row view), for loops that switch plant
    every sample.
    """
    return (pp[i, 0], pp[i, 1], pp[i, 2], pp[i, 3], pp[i, 4], pp[i, 5], pp[i, 6],
            pp[i, 7], pp[i, 8], pp[i, 9], pp[i, 10], pp[i, 11], pp[i, 12], pp[i, 13],
            pp[i, 14], pp[i, 15], pp[i, 16], pp[i, 17], pp[i, 18], pp[i, 19], pp[i, 20],
            pp[i, 21], pp[i, 22], pp[i, 23], pp[i, 24], pp[i, 25], pp[i, 26], pp[i, 27],
            pp[i, 28], pp[i, 29], pp[i, 30], pp[i, 31], pp[i, 32], pp[i, 33], pp[i, 34],
            pp[i, 35], pp[i, 36], pp[i, 37], pp[i, 38], pp[i, 39], pp[i, 40], pp[i, 41],
            pp[i, 42], pp[i, 43], pp[i, 44], pp[i, 45], pp[i, 46], pp[i, 47], pp[i, 48],
            pp[i, 49], pp[i, 50], pp[i, 51], pp[i, 52], pp[i, 53], pp[i, 54], pp[i, 55],
            pp[i, 56], pp[i, 57], pp[i, 58], pp[i, 59], pp[i, 60], pp[i, 61], pp[i, 62],
            pp[i, 63], pp[i, 64], pp[i, 65], pp[i, 66], pp[i, 67], pp[i, 68], pp[i, 69],
            pp[i, 70], pp[i, 71], pp[i, 72], pp[i, 73], pp[i, 74], pp[i, 75], pp[i, 76],
            pp[i, 77])


@njit(cache=True, inline="always")
def load_state(st: PlantState, i: int) -> tuple:
    """Return the state of plant ``i`` as the flat 21-float tuple of the scalar core."""
    return (st.x[i, 0], st.x[i, 1], st.x[i, 2], st.xdot[i, 0], st.xdot[i, 1], st.xdot[i, 2],
            st.v[i, 0], st.v[i, 1], st.v[i, 2], st.v_lag[i, 0], st.v_lag[i, 1],
            st.v_lag[i, 2], st.h[i, 0], st.h[i, 1], st.h[i, 2], st.q_meas[i, 0],
            st.q_meas[i, 1], st.q_meas[i, 2], st.vel[i, 0], st.vel[i, 1], st.vel[i, 2])


@njit(cache=True, inline="always")
def store_state(st: PlantState, i: int, s: tuple) -> None:
    """Write the flat state tuple ``s`` (see :func:`load_state`) back to plant ``i``."""
    st.x[i, 0] = s[0]
    st.x[i, 1] = s[1]
    st.x[i, 2] = s[2]
    st.xdot[i, 0] = s[3]
    st.xdot[i, 1] = s[4]
    st.xdot[i, 2] = s[5]
    st.v[i, 0] = s[6]
    st.v[i, 1] = s[7]
    st.v[i, 2] = s[8]
    st.v_lag[i, 0] = s[9]
    st.v_lag[i, 1] = s[10]
    st.v_lag[i, 2] = s[11]
    st.h[i, 0] = s[12]
    st.h[i, 1] = s[13]
    st.h[i, 2] = s[14]
    st.q_meas[i, 0] = s[15]
    st.q_meas[i, 1] = s[16]
    st.q_meas[i, 2] = s[17]
    st.vel[i, 0] = s[18]
    st.vel[i, 1] = s[19]
    st.vel[i, 2] = s[20]


@njit(cache=True, inline="always", error_model="numpy")
def bouc_wen_step(h: float, dv: float, alpha: float, beta: float, gamma: float) -> float:
    """Return the Bouc–Wen state after a voltage step ``dv`` (docs/model.md §2, n = 1) [V]."""
    return h + alpha * dv - beta * abs(dv) * h - gamma * dv * abs(h)


@njit(cache=True, error_model="numpy")
def _actuator(p: tuple, a: int, u0: float, u1: float, u2: float, v_prev: float,
              vl: float, h: float) -> tuple[float, float, float, float, int]:
    """Run amplifier and Bouc–Wen of actuator ``a``; return ``(v, v_lag, h, stroke, sat_flag)``."""
    o = P.I_A + 3 * a
    vb = p[P.I_VBIAS]
    v = vb + p[o] * u0 + p[o + 1] * u1 + p[o + 2] * u2
    if p[P.I_SW_LAG] != 0.0:
        vl = vl + p[P.I_LAG_A] * (v - vl)
        v = vl
    sat = 0
    if p[P.I_SW_CLIP] != 0.0 and (v < p[P.I_VMIN] or v > p[P.I_VMAX]):
        v = _clip(v, p[P.I_VMIN], p[P.I_VMAX])
        sat = FLAG_SAT
    if p[P.I_SW_HYST] != 0.0:
        dv = v - v_prev
        h = bouc_wen_step(h, dv, p[P.I_BW_ALPHA], p[P.I_BW_BETA], p[P.I_BW_GAMMA])
    return v, vl, h, p[P.I_STROKE] * (v - vb - h), sat


@njit(cache=True, inline="always", error_model="numpy")
def _axis(p: tuple, ax: int, d0: float, d1: float, d2: float, x: float,
          xd: float) -> tuple[float, float]:
    """Step coupling and exact ZOH of axis ``ax``; return the new ``(x, xdot)``."""
    j = P.I_JTRUE + 3 * ax
    qs = p[j] * d0 + p[j + 1] * d1 + p[j + 2] * d2
    o = P.I_PHI + 4 * ax
    g = P.I_GAM + 2 * ax
    return (p[o] * x + p[o + 1] * xd + p[g] * qs,
            p[o + 2] * x + p[o + 3] * xd + p[g + 1] * qs)


@njit(cache=True, error_model="numpy")
def _probe(p: tuple, j: int, x0: float, x1: float, x2: float,
           rs: np.uint64) -> tuple[float, np.uint64, int]:
    """Return probe ``j``'s reading minus the nominal gap [m]: ``(gap, rs, probe_flag)``."""
    o = P.I_M + 3 * j
    gap0 = p[P.I_GAP0]
    rng_ = p[P.I_RANGE]
    g = gap0 + p[o] * x0 + p[o + 1] * x1 + p[o + 2] * x2
    sig = p[P.I_NOISE] if p[P.I_SW_NOISE] != 0.0 else 0.0
    if sig != 0.0:
        rs, z = normal(rs)
        g += sig * z
    flag = 0
    if g < 0.0 or g > rng_:
        flag = FLAG_PROBE
        if p[P.I_SW_PCLIP] != 0.0:
            g = _clip(g, 0.0, rng_)
    if p[P.I_SW_QUANT] != 0.0:
        code = math.floor(g * p[P.I_INV_LSB] + 0.5)
        code = _clip(code, 0.0, p[P.I_QMAX])
        g = code * p[P.I_LSB]
    return g - gap0, rs, flag


@njit(cache=True, inline="always", error_model="numpy")
def _recon(p: tuple, j: int, g0: float, g1: float, g2: float, qm: float,
           w: float) -> tuple[float, float]:
    """Return pose coordinate ``j`` from the gaps and its velocity estimate: ``(q, vel)``."""
    o = P.I_MINV + 3 * j
    q = p[o] * g0 + p[o + 1] * g1 + p[o + 2] * g2
    raw = (q - qm) * p[P.I_INV_DT]
    if p[P.I_SW_VFILT] != 0.0:
        w = w + p[P.I_VEL_A] * (raw - w)
    else:
        w = raw
    return q, w


@njit(cache=True, inline="always", error_model="numpy")
def measure_core(p: tuple, x0: float, x1: float, x2: float, qm0: float, qm1: float,
                 qm2: float, w0: float, w1: float, w2: float,
                 rs: np.uint64) -> tuple:
    """Scalar form of :func:`measure`: ``(qm0, qm1, qm2, w0, w1, w2, flag, rs)``."""
    g0, rs, f0 = _probe(p, 0, x0, x1, x2, rs)
    g1, rs, f1 = _probe(p, 1, x0, x1, x2, rs)
    g2, rs, f2 = _probe(p, 2, x0, x1, x2, rs)
    q0, w0 = _recon(p, 0, g0, g1, g2, qm0, w0)
    q1, w1 = _recon(p, 1, g0, g1, g2, qm1, w1)
    q2, w2 = _recon(p, 2, g0, g1, g2, qm2, w2)
    return q0, q1, q2, w0, w1, w2, f0 | f1 | f2, rs


@njit(cache=True, inline="always", error_model="numpy")
def step_core(p: tuple, s: tuple, rs: np.uint64, u0: float, u1: float,
              u2: float) -> tuple:
    """Apply effort ``(u0, u1, u2)`` to one plant for one sample and measure.

    The whole chain of docs/model.md §2 on the flat state tuple ``s``
    (:func:`load_state`, from ``t_k`` to ``t_{k+1}``) with the packed
    parameters ``p`` (:func:`params_row`) and the plant's noise generator
    state ``rs``: allocation, amplifier clip (``FLAG_SAT``), Bouc–Wen, coupled
    kinematics, exact ZOH modal step, probes with noise, range clip
    (``FLAG_PROBE``) and ADC, pose reconstruction, velocity filter.

    Returns
    -------
    tuple
        ``(s_new, rs, flag)``; the voltages applied are ``s_new[6:9]``.
    """
    (x0, x1, x2, xd0, xd1, xd2, v0, v1, v2, vl0, vl1, vl2, h0, h1, h2,
     qm0, qm1, qm2, w0, w1, w2) = s
    v0, vl0, h0, d0, f0 = _actuator(p, 0, u0, u1, u2, v0, vl0, h0)
    v1, vl1, h1, d1, f1 = _actuator(p, 1, u0, u1, u2, v1, vl1, h1)
    v2, vl2, h2, d2, f2 = _actuator(p, 2, u0, u1, u2, v2, vl2, h2)
    x0, xd0 = _axis(p, 0, d0, d1, d2, x0, xd0)
    x1, xd1 = _axis(p, 1, d0, d1, d2, x1, xd1)
    x2, xd2 = _axis(p, 2, d0, d1, d2, x2, xd2)
    qm0, qm1, qm2, w0, w1, w2, fm, rs = measure_core(p, x0, x1, x2, qm0, qm1, qm2,
                                                     w0, w1, w2, rs)
    s = (x0, x1, x2, xd0, xd1, xd2, v0, v1, v2, vl0, vl1, vl2, h0, h1, h2,
         qm0, qm1, qm2, w0, w1, w2)
    return s, rs, f0 | f1 | f2 | fm


@njit(cache=True, inline="always", error_model="numpy")
def measure(p: np.ndarray, sv: tuple, rs: np.uint64) -> tuple[int, np.uint64]:
    """Read the three probes of one plant and update its measured pose.

    ``p`` is the packed parameter row of the plant (shape (N_PARAMS,)) and
    ``sv`` its row views (:func:`env_view`), ``rs`` its generator state. Writes
    the measured pose and the velocity estimate from the true pose; returns
    ``(flag, rs)``: the probe flag (0 or ``FLAG_PROBE``) and the new generator
    state.
    """
    x = sv[0]
    qm = sv[5]
    vel = sv[6]
    q0, q1, q2, w0, w1, w2, flag, rs = measure_core(
        params_tuple(p), x[0], x[1], x[2], qm[0], qm[1], qm[2], vel[0], vel[1], vel[2], rs)
    qm[0] = q0
    qm[1] = q1
    qm[2] = q2
    vel[0] = w0
    vel[1] = w1
    vel[2] = w2
    return flag, rs


@njit(cache=True, error_model="numpy")
def reset_plant(pp: np.ndarray, st: PlantState, i: int) -> int:
    """Put plant ``i`` at rest at the zero pose (bias voltage, ``h = 0``) and measure.

    The generator state ``st.rng[i]`` is left as seeded; the first reading
    draws noise from it. The velocity estimate starts at zero.
    """
    vb = pp[i, P.I_VBIAS]
    for j in range(3):
        st.x[i, j] = 0.0
        st.xdot[i, j] = 0.0
        st.v[i, j] = vb
        st.v_lag[i, j] = vb
        st.h[i, j] = 0.0
        st.vel[i, j] = 0.0
        st.q_meas[i, j] = 0.0
    flag, rs = measure(pp[i], env_view(st, i), st.rng[i])
    st.rng[i] = rs
    for j in range(3):
        st.vel[i, j] = 0.0
    return flag


@njit(cache=True, error_model="numpy")
def run_open_loop(pp: np.ndarray, st: PlantState, efforts: np.ndarray, q_true: np.ndarray,
                  q_meas: np.ndarray, vel: np.ndarray, volts: np.ndarray,
                  flags: np.ndarray) -> None:
    """Run every plant of the batch through its effort sequence in one call.

    Parameters
    ----------
    pp : numpy.ndarray, shape (n_envs, N_PARAMS)
    st : PlantState
        Advanced in place by ``n_steps`` samples.
    efforts : numpy.ndarray, shape (n_envs, n_steps, 3)
        Effort applied over each sample (effort units).
    q_true, q_meas, vel, volts : numpy.ndarray, shape (n_envs, n_steps, 3)
        Receive the true pose [m, rad], measured pose, velocity estimate
        [m/s, rad/s] at ``t_k`` and the voltages over ``[t_k, t_{k+1})`` [V].
    flags : numpy.ndarray of int8, shape (n_envs, n_steps)
        Receive the step flags (bit 1: saturation over the step; bit 2: probe
        out of range at ``t_{k+1}``).
    """
    n, t = efforts.shape[0], efforts.shape[1]
    for i in range(n):
        p = params_tuple(pp[i])
        s = load_state(st, i)
        rs = st.rng[i]
        for k in range(t):
            q_true[i, k, 0] = s[0]
            q_true[i, k, 1] = s[1]
            q_true[i, k, 2] = s[2]
            q_meas[i, k, 0] = s[15]
            q_meas[i, k, 1] = s[16]
            q_meas[i, k, 2] = s[17]
            vel[i, k, 0] = s[18]
            vel[i, k, 1] = s[19]
            vel[i, k, 2] = s[20]
            s, rs, f = step_core(p, s, rs, efforts[i, k, 0], efforts[i, k, 1],
                                 efforts[i, k, 2])
            volts[i, k, 0] = s[6]
            volts[i, k, 1] = s[7]
            volts[i, k, 2] = s[8]
            flags[i, k] = f
        store_state(st, i, s)
        st.rng[i] = rs


@njit(cache=True, error_model="numpy")
def run_open_loop_final(pp: np.ndarray, st: PlantState, efforts: np.ndarray,
                        counts: np.ndarray) -> None:
    """Like :func:`run_open_loop` but record nothing: only advance the state.

    Parameters
    ----------
    pp : numpy.ndarray, shape (n_envs, N_PARAMS)
    st : PlantState
        Advanced in place by ``n_steps`` samples.
    efforts : numpy.ndarray, shape (n_envs, n_steps, 3)
    counts : numpy.ndarray of int64, shape (n_envs, 2)
        Incremented by the number of saturated samples (column 0) and of
        samples with a probe out of range (column 1).
    """
    n, t = efforts.shape[0], efforts.shape[1]
    for i in range(n):
        p = params_tuple(pp[i])
        s = load_state(st, i)
        rs = st.rng[i]
        n_sat = 0
        n_probe = 0
        for k in range(t):
            s, rs, f = step_core(p, s, rs, efforts[i, k, 0], efforts[i, k, 1],
                                 efforts[i, k, 2])
            if f & FLAG_SAT:
                n_sat += 1
            if f & FLAG_PROBE:
                n_probe += 1
        store_state(st, i, s)
        st.rng[i] = rs
        counts[i, 0] += n_sat
        counts[i, 1] += n_probe


@njit(cache=True, error_model="numpy")
def _run_pose_one(pp: np.ndarray, st: PlantState, efforts: np.ndarray, q_true: np.ndarray,
                  i: int) -> None:
    """Run plant ``i`` of a batch through its efforts, recording the true pose."""
    p = params_tuple(pp[i])
    s = load_state(st, i)
    rs = st.rng[i]
    for k in range(efforts.shape[1]):
        q_true[i, k, 0] = s[0]
        q_true[i, k, 1] = s[1]
        q_true[i, k, 2] = s[2]
        s, rs, f = step_core(p, s, rs, efforts[i, k, 0], efforts[i, k, 1], efforts[i, k, 2])
    store_state(st, i, s)
    st.rng[i] = rs


@njit(cache=True, error_model="numpy", parallel=True)
def run_open_loop_pose(pp: np.ndarray, st: PlantState, efforts: np.ndarray,
                       q_true: np.ndarray) -> None:
    """Like :func:`run_open_loop` but record the true pose alone, plants in parallel.

    What a grey-box fit needs of each candidate plant of a batch (a finite-difference
    Jacobian runs one plant per parameter): the plants run on numba's threads, each
    with the step of :func:`step_core`, so a plant's numbers do not depend on the
    thread count.

    Parameters
    ----------
    pp : numpy.ndarray, shape (n_envs, N_PARAMS)
    st : PlantState
        Advanced in place by ``n_steps`` samples.
    efforts : numpy.ndarray, shape (n_envs, n_steps, 3)
    q_true : numpy.ndarray, shape (n_envs, n_steps, 3)
        Receives the true pose at ``t_k`` [m, rad].
    """
    for i in prange(efforts.shape[0]):
        _run_pose_one(pp, st, efforts, q_true, i)
