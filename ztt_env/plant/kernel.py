"""Compiled plant chain: one step, a measurement and a whole open-loop run.

The chain of MODEL.md §2, for plant ``i`` of a batch:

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
closed-loop kernels of :mod:`baselines` call in the same compiled loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ztt_env.plant import packing as P
from ztt_env.plant.rng import normal
from ztt_env.plant.state import PlantState

__all__ = ["FLAG_SAT", "FLAG_PROBE", "env_view", "plant_step", "measure", "reset_plant",
           "run_open_loop"]

#: Bit set in a step's flags when an amplifier output was clipped.
FLAG_SAT = 1
#: Bit set when a probe gap left ``[0, probe_range]`` (reading clipped).
FLAG_PROBE = 2


@njit(cache=True, inline="always", error_model="numpy")
def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True, inline="always")
def env_view(st: PlantState, i: int) -> tuple:
    """Return the row views of plant ``i``: ``(x, xdot, v, v_lag, h, q_meas, vel)``.

    Each is a 1-D view (length 3) into the batch arrays, so the
    compiled step works on one plant without re-indexing the batch every sample.
    """
    return (st.x[i], st.xdot[i], st.v[i], st.v_lag[i], st.h[i], st.q_meas[i], st.vel[i])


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
    gap0 = p[P.I_GAP0]
    rng_ = p[P.I_RANGE]
    lsb = p[P.I_LSB]
    inv_lsb = 1.0 / lsb
    sig = p[P.I_NOISE] if p[P.I_SW_NOISE] != 0.0 else 0.0
    flag = 0
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    for j in range(3):
        g = gap0 + p[P.I_M + 3 * j] * x[0] + p[P.I_M + 3 * j + 1] * x[1] \
            + p[P.I_M + 3 * j + 2] * x[2]
        if sig != 0.0:
            rs, z = normal(rs)
            g += sig * z
        if g < 0.0 or g > rng_:
            flag = FLAG_PROBE
            if p[P.I_SW_PCLIP] != 0.0:
                g = _clip(g, 0.0, rng_)
        if p[P.I_SW_QUANT] != 0.0:
            code = math.floor(g * inv_lsb + 0.5)
            code = _clip(code, 0.0, p[P.I_QMAX])
            g = code * lsb
        g -= gap0
        if j == 0:
            g0 = g
        elif j == 1:
            g1 = g
        else:
            g2 = g
    inv_dt = 1.0 / p[P.I_DT]
    a = p[P.I_VEL_A]
    filt = p[P.I_SW_VFILT] != 0.0
    for j in range(3):
        q = p[P.I_MINV + 3 * j] * g0 + p[P.I_MINV + 3 * j + 1] * g1 \
            + p[P.I_MINV + 3 * j + 2] * g2
        raw = (q - qm[j]) * inv_dt
        if filt:
            vel[j] += a * (raw - vel[j])
        else:
            vel[j] = raw
        qm[j] = q
    return flag, rs


@njit(cache=True, inline="always", error_model="numpy")
def plant_step(p: np.ndarray, sv: tuple, rs: np.uint64, u0: float, u1: float,
               u2: float, v_out: np.ndarray) -> tuple[int, np.uint64]:
    """Apply effort ``(u0, u1, u2)`` to plant ``i`` for one sample and measure.

    Parameters
    ----------
    p : numpy.ndarray, shape (N_PARAMS,)
        Packed parameters of plant ``i`` (a row of the batch's array).
    sv : tuple of numpy.ndarray
        Row views of the plant's state (:func:`env_view`), advanced in place
        from ``t_k`` to ``t_{k+1}``.
    rs : numpy.uint64
        Generator state of the plant (sensor noise).
    u0, u1, u2 : float
        Cartesian effort (effort units, MODEL.md §2.1).
    v_out : numpy.ndarray, shape (3,)
        Receives the amplifier output voltages applied over the step [V].

    Returns
    -------
    flag : int
        Flags of the step: ``FLAG_SAT`` if an amplifier clipped, ``FLAG_PROBE``
        if a probe reading at ``t_{k+1}`` was out of range.
    rs : numpy.uint64
        The advanced generator state.
    """
    x = sv[0]
    xd = sv[1]
    vv = sv[2]
    vl = sv[3]
    hh = sv[4]
    flag = 0
    vb = p[P.I_VBIAS]
    lag = p[P.I_SW_LAG] != 0.0
    la = p[P.I_LAG_A]
    hyst = p[P.I_SW_HYST] != 0.0
    al = p[P.I_BW_ALPHA]
    be = p[P.I_BW_BETA]
    ga = p[P.I_BW_GAMMA]
    stroke = p[P.I_STROKE]
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    for a in range(3):
        v = vb + p[P.I_A + 3 * a] * u0 + p[P.I_A + 3 * a + 1] * u1 + p[P.I_A + 3 * a + 2] * u2
        if lag:
            vl[a] += la * (v - vl[a])
            v = vl[a]
        if p[P.I_SW_CLIP] != 0.0 and (v < p[P.I_VMIN] or v > p[P.I_VMAX]):
            v = _clip(v, p[P.I_VMIN], p[P.I_VMAX])
            flag |= FLAG_SAT
        h = hh[a]
        if hyst:
            dv = v - vv[a]
            h = h + al * dv - be * abs(dv) * h - ga * dv * abs(h)
            hh[a] = h
        vv[a] = v
        v_out[a] = v
        d = stroke * (v - vb - h)
        if a == 0:
            d0 = d
        elif a == 1:
            d1 = d
        else:
            d2 = d
    for ax in range(3):
        qs = p[P.I_JTRUE + 3 * ax] * d0 + p[P.I_JTRUE + 3 * ax + 1] * d1 \
            + p[P.I_JTRUE + 3 * ax + 2] * d2
        x0 = x[ax]
        x1 = xd[ax]
        o = P.I_PHI + 4 * ax
        g = P.I_GAM + 2 * ax
        x[ax] = p[o] * x0 + p[o + 1] * x1 + p[g] * qs
        xd[ax] = p[o + 2] * x0 + p[o + 3] * x1 + p[g + 1] * qs
    f, rs = measure(p, sv, rs)
    return flag | f, rs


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
    vbuf = np.empty(3)
    for i in range(n):
        p = pp[i]
        sv = env_view(st, i)
        rs = st.rng[i]
        for k in range(t):
            for j in range(3):
                q_true[i, k, j] = st.x[i, j]
                q_meas[i, k, j] = st.q_meas[i, j]
                vel[i, k, j] = st.vel[i, j]
            f, rs = plant_step(p, sv, rs, efforts[i, k, 0], efforts[i, k, 1],
                               efforts[i, k, 2], vbuf)
            for j in range(3):
                volts[i, k, j] = vbuf[j]
            flags[i, k] = f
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
    vbuf = np.empty(3)
    for i in range(n):
        p = pp[i]
        sv = env_view(st, i)
        rs = st.rng[i]
        for k in range(t):
            f, rs = plant_step(p, sv, rs, efforts[i, k, 0], efforts[i, k, 1],
                               efforts[i, k, 2], vbuf)
            if f & FLAG_SAT:
                counts[i, 0] += 1
            if f & FLAG_PROBE:
                counts[i, 1] += 1
        st.rng[i] = rs
