"""Compiled control laws and the closed-loop kernel (plant and controller in one loop).

One kernel, :func:`closed_loop`, serves every closed-loop use: a whole
reference with every sample recorded (:func:`ztt_env.loop.simulate`), a batch
with running metrics only (:func:`ztt_env.loop.simulate_batch`), and a chunk of
``n`` steps with a held residual (the Gymnasium env's
``control_decimation``). The control laws exist once, here
(:func:`law_core`, :func:`ndo_core`); the Python controllers call them too.
Controllers are
selected by an integer code, so PID, SMC, SMC-NDO and "none" share the loop.

Packed controller parameters ``cp`` (per plant, ``N_CTRL``):
``[kind, dt, anti_windup]`` then per axis ``kp ki kd lambda_p lambda_i lambda_d
a1 a2 l m c k`` and the derived ``m λi/λd, m λp/λd, c/m, k/m, l/m``
(:func:`finish_pack`, so the loop does not divide). Controller state ``cs``
(per plant, ``N_CSTATE``):
``int_e (3), z (3), d_hat (3), u_base (3), sat_prev``, then the linear residual
law's hysteresis state (:func:`hysteresis_features`): ``ĥ (3), v (3), lp (3)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ztt_env.plant.kernel import (
    FLAG_PROBE,
    FLAG_SAT,
    bouc_wen_step,
    load_state,
    params_row,
    params_tuple,
    step_core,
    store_state,
)
from ztt_env.plant.state import PlantState

__all__ = [
    "KIND_NONE", "KIND_PID", "KIND_SMC", "KIND_SMC_NDO", "KIND_NAMES", "N_CTRL", "N_CSTATE",
    "N_ACC",
    "closed_loop", "finish_pack", "ctrl_tuple", "law_core", "ndo_core", "law_step", "ndo_step",
    "use_phased", "N_RES", "MAX_LOOKAHEAD", "residual_core", "hysteresis_features",
    "hysteresis_feature_series", "closed_loop_window",
]

KIND_NONE = 0
KIND_PID = 1
KIND_SMC = 2
KIND_SMC_NDO = 3
#: Name of each law, indexed by its code.
KIND_NAMES: tuple[str, ...] = ("none", "pid", "smc", "smc_ndo")

C_KIND = 0
C_DT = 1
C_AW = 2
C_AXIS = 3  # start of the per-axis blocks
C_STRIDE = 17
(G_KP, G_KI, G_KD, G_LP, G_LI, G_LD, G_A1, G_A2, G_L, G_M, G_C, G_K) = range(12)
# derived per-axis constants (finish_pack): m li/ld, m lp/ld, c/m, k/m, l/m
(G_MLI_LD, G_MLP_LD, G_C_M, G_K_M, G_L_M) = range(12, 17)
N_CTRL = C_AXIS + 3 * C_STRIDE

S_INT = 0
S_Z = 3
S_DHAT = 6
S_UBASE = 9
S_SATPREV = 12
# the linear residual law's nominal inverse-hysteresis feed-forward (hysteresis_features)
S_HH = 13  # 3: Bouc-Wen state of the nominal inverse, per actuator [V]
S_HV = 16  # 3: its last voltage, per actuator, relative to the bias [V]
S_HLP = 19  # 3: the low-passed feed-forward, per axis [effort units]
N_CSTATE = 22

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

# Packed linear residual law (per plant, ``N_RES``; :func:`residual_core`). Row of a
# plain controller: all zeros (``R_ON`` 0, the law is skipped).
R_ON = 0  # 1: the linear residual law runs
R_SQUASH = 1  # 0: tanh, 1: clip to [-1, 1]
R_NLA = 2  # lookahead samples used (<= MAX_LOOKAHEAD)
R_SCALE = 3  # 3: bound per axis [effort units]
R_OFF = 6  # MAX_LOOKAHEAD: lookahead offsets [plant samples]
#: Most lookahead samples of the linear residual law.
MAX_LOOKAHEAD = 8
# the nominal inverse-hysteresis feed-forward (hysteresis_features; nominal plant)
R_HYST = R_OFF + MAX_LOOKAHEAD  # 1: it runs
R_HM = R_HYST + 1  # 3x3 row-major: reference pose -> inverse's voltage ρ A diag(1/G0) [V/(m, rad)]
R_HAI = R_HM + 9  # 3x3 row-major: A^-1, voltage -> effort [effort units/V]
R_HU = R_HAI + 9  # 3: (ρ - 1) / G0 per axis [effort units/(m, rad)]
R_HBW = R_HU + 3  # 3: Bouc-Wen α [-], β, γ [1/V]
R_HVLO = R_HBW + 3  # amplifier range relative to the bias: low, high [V]
R_HVHI = R_HVLO + 1
R_HLP = R_HVHI + 1  # 3: low-pass coefficient 1 - exp(-ω_c dt) per axis [-]
R_W = R_HLP + 3  # start of the per-axis weight blocks
# per-axis weights (SI: the normalisation is folded in when packing): measured error,
# velocity estimate, last base effort, last NDO estimate, bias, the high- and low-passed
# parts of the hysteresis feed-forward, then the lookahead
(F_ERR, F_VEL, F_UBASE, F_DHAT, F_BIAS, F_HFF, F_HLP) = range(7)
F_LA = 7
F_STRIDE = F_LA + MAX_LOOKAHEAD
N_RES = R_W + 3 * F_STRIDE

#: Chunks shorter than this (and batches of more than one) run phase by phase.
PHASED_MAX_STEPS = 4


@njit(cache=True)
def use_phased(n_envs: int, n_steps: int) -> bool:
    """Return whether :func:`closed_loop` runs a chunk sample by sample across the batch.

    The one place the serial/phased choice is made: short chunks of a batch
    (the vector env) interleave the plants; a single plant or a long chunk runs
    plant by plant with its state in registers. Both give the same numbers.
    """
    return n_envs > 1 and n_steps < PHASED_MAX_STEPS


if N_CTRL != 54:  # ctrl_tuple lists every entry of the packed row
    raise ImportError("ztt_env.loop.kernels.ctrl_tuple is out of date with N_CTRL")


def finish_pack(cp: np.ndarray) -> np.ndarray:
    """Fill the derived per-axis constants of a packed controller row in place.

    Parameters
    ----------
    cp : numpy.ndarray, shape (N_CTRL,)
        Packed controller parameters with the gains and the nominal model set.

    Returns
    -------
    numpy.ndarray, shape (N_CTRL,)
        ``cp`` itself, with ``m λi/λd``, ``m λp/λd``, ``c/m``, ``k/m`` and
        ``l/m`` per axis (IEEE results, inf or nan where a divisor is 0, as the
        compiled loop would get).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        for ax in range(3):
            g = C_AXIS + C_STRIDE * ax
            m = np.float64(cp[g + G_M])
            cp[g + G_MLI_LD] = m * (np.float64(cp[g + G_LI]) / np.float64(cp[g + G_LD]))
            cp[g + G_MLP_LD] = m * (np.float64(cp[g + G_LP]) / np.float64(cp[g + G_LD]))
            cp[g + G_C_M] = np.float64(cp[g + G_C]) / m
            cp[g + G_K_M] = np.float64(cp[g + G_K]) / m
            cp[g + G_L_M] = np.float64(cp[g + G_L]) / m
    return cp


@njit(cache=True, inline="always")
def ctrl_tuple(c: np.ndarray) -> tuple:
    """Return a packed controller row (shape (N_CTRL,)) as a tuple of floats."""
    return (c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8],
            c[9], c[10], c[11], c[12], c[13], c[14], c[15], c[16], c[17],
            c[18], c[19], c[20], c[21], c[22], c[23], c[24], c[25], c[26],
            c[27], c[28], c[29], c[30], c[31], c[32], c[33], c[34], c[35],
            c[36], c[37], c[38], c[39], c[40], c[41], c[42], c[43], c[44],
            c[45], c[46], c[47], c[48], c[49], c[50], c[51], c[52], c[53])


@njit(cache=True, inline="always")
def ctrl_row(cp: np.ndarray, i: int) -> tuple:
    """Return row ``i`` of packed controllers ``cp`` (n, N_CTRL) as a tuple (no row view)."""
    return (cp[i, 0], cp[i, 1], cp[i, 2], cp[i, 3], cp[i, 4], cp[i, 5], cp[i, 6],
            cp[i, 7], cp[i, 8], cp[i, 9], cp[i, 10], cp[i, 11], cp[i, 12], cp[i, 13],
            cp[i, 14], cp[i, 15], cp[i, 16], cp[i, 17], cp[i, 18], cp[i, 19], cp[i, 20],
            cp[i, 21], cp[i, 22], cp[i, 23], cp[i, 24], cp[i, 25], cp[i, 26], cp[i, 27],
            cp[i, 28], cp[i, 29], cp[i, 30], cp[i, 31], cp[i, 32], cp[i, 33], cp[i, 34],
            cp[i, 35], cp[i, 36], cp[i, 37], cp[i, 38], cp[i, 39], cp[i, 40], cp[i, 41],
            cp[i, 42], cp[i, 43], cp[i, 44], cp[i, 45], cp[i, 46], cp[i, 47], cp[i, 48],
            cp[i, 49], cp[i, 50], cp[i, 51], cp[i, 52], cp[i, 53])


#: Taylor coefficients of tanh, x**3 .. x**15 (2**(2n)(2**(2n)-1) B_2n / (2n)!).
_TANH_C = (-1.0 / 3.0, 2.0 / 15.0, -17.0 / 315.0, 62.0 / 2835.0, -1382.0 / 155925.0,
           21844.0 / 6081075.0, -929569.0 / 638512875.0)
#: Below this |x| the series through x**15 is exact to < 1e-18 relative (next term
#: 5.9e-4 x**17): only the rounding of its evaluation is left (0.51 ulp, tested).
TANH_SERIES_MAX = 0.1


@njit(cache=True, error_model="numpy")
def tanh(x: float) -> float:
    """``tanh(x)``: a short odd series for the small ``|x|`` of the switching term, else libm.

    The sliding variable is almost always far below 0.1 in a tracking loop,
    where libm's ``tanh`` (an ``expm1`` and a division behind sign and range
    branches) cost about 12 ns of a sample's ~150 ns in the vector env.
    Measured against 120-bit values on ``|x| < 0.1``: within 0.51 ulp of the
    exact value (libm's ``tanh``: 1.6 ulp); at most 2 ulp from ``math.tanh``
    (tested).
    """
    if abs(x) < TANH_SERIES_MAX:
        c3, c5, c7, c9, c11, c13, c15 = _TANH_C
        x2 = x * x
        t = x + x * x2 * (c3 + x2 * (c5 + x2 * (c7 + x2 * (c9 + x2 * (c11 + x2 * (
            c13 + x2 * c15))))))
        return math.copysign(t, x)  # odd, and tanh(-0.0) = -0.0 as in libm
    return math.tanh(x)


@njit(cache=True, error_model="numpy")
def law_core(c: tuple, kind: int, ax: int, q: float, qd: float, r: float, rd: float,
             rdd: float, integ: float, satprev: float, z: float,
             dhat: float) -> tuple[float, float, float]:
    """Return the base effort of one axis (docs/model.md §3) from a :func:`ctrl_tuple` row.

    PID with conditional-integration anti-windup, SMC with the ``tanh``
    switching term, SMC-NDO minus the disturbance estimate ``d̂ = z + l x2``
    (``z`` is advanced after the plant step by :func:`ndo_core`). The
    divisions ``m λi/λd`` and ``m λp/λd`` are packed precomputed.

    Parameters
    ----------
    c : tuple of float
        Packed controller parameters.
    kind : int
        Controller code (``KIND_*``).
    ax : int
        Axis index.
    q, qd, r, rd, rdd : float
        Measured pose, velocity estimate, reference position, velocity and
        acceleration (SI).
    integ, satprev, z, dhat : float
        The axis's integral, the saturation flag of the last sample, the NDO
        state and the last disturbance estimate.

    Returns
    -------
    tuple of float
        ``(u, integ, dhat)``: base effort (effort units), updated integral and
        disturbance estimate.
    """
    if kind == KIND_NONE:
        return 0.0, integ, 0.0
    g = C_AXIS + C_STRIDE * ax
    dt = c[C_DT]
    e = q - r
    ed = qd - rd
    if kind == KIND_PID:
        if not (c[C_AW] != 0.0 and satprev != 0.0):
            integ = integ + e * dt
        return -(c[g + G_KP] * e + c[g + G_KI] * integ + c[g + G_KD] * ed), integ, dhat
    integ = integ + e * dt
    s = c[g + G_LP] * e + c[g + G_LI] * integ + c[g + G_LD] * ed
    u = (c[g + G_C] * qd + c[g + G_K] * q + c[g + G_M] * rdd - c[g + G_MLI_LD] * e
         - c[g + G_MLP_LD] * ed - c[g + G_A1] * s - c[g + G_A2] * tanh(s))
    if kind == KIND_SMC_NDO:
        dhat = z + c[g + G_L] * qd
        u -= dhat
    else:
        dhat = 0.0
    return u, integ, dhat


@njit(cache=True, error_model="numpy")
def ndo_core(c: tuple, ax: int, q: float, qd: float, u: float, z: float) -> float:
    """Return the NDO state ``z`` one sample on (forward Euler).

    ``z' = -(l/m) z - (l/m)(l x2) - l f(x) - (l/m) u`` with
    ``f = -(c/m) x2 - (k/m) x1``; ``u`` is the total effort applied.
    """
    g = C_AXIS + C_STRIDE * ax
    lgain = c[g + G_L]
    lm = c[g + G_L_M]
    f = -c[g + G_C_M] * qd - c[g + G_K_M] * q
    zdot = -lm * z - lm * (lgain * qd) - lgain * f - lm * u
    return z + c[C_DT] * zdot


@njit(cache=True, error_model="numpy")
def hysteresis_features(rp: np.ndarray, i: int, cs: np.ndarray, r0: float, r1: float,
                        r2: float) -> tuple[float, float, float, float, float, float]:
    """Advance the law's nominal inverse-hysteresis feed-forward by one sample.

    The nominal Bouc–Wen inverse (Rakotondrabe's inverse multiplicative
    structure, discretised as the plant's Bouc–Wen is, docs/model.md §2)
    driven by the reference: per actuator the voltage
    ``v = ρ A diag(1/G0) r + ĥ`` (relative to the bias, clipped to the
    amplifier's range) makes the nominal stroke ``d_p (v − ĥ) / ρ`` the one
    that puts the nominal plant at ``r`` quasi-statically; ``ĥ`` then advances
    with ``Δv`` by the nominal Bouc–Wen law. The feed-forward is the effort
    this adds to the nominal one, ``ff = A⁻¹ (v) − r / G0 = (ρ − 1) r / G0
    + A⁻¹ ĥ`` (with ``ĥ`` of the previous sample), and ``lp`` is ``ff``
    through a first-order low-pass (coefficient ``rp[i, R_HLP + ax]``). The
    features are ``ff − lp`` and ``lp`` (two nearly uncorrelated inputs, where
    ``ff`` and ``lp`` are nearly collinear).
    State: ``cs[i, S_HH:S_HH + 3]``, ``cs[i, S_HV:S_HV + 3]``,
    ``cs[i, S_HLP:S_HLP + 3]`` (zeros: at rest at the bias).

    Parameters
    ----------
    rp : numpy.ndarray, shape (n, N_RES)
    i : int
        Plant row.
    cs : numpy.ndarray, shape (n, N_CSTATE)
        Controller state, advanced in place.
    r0, r1, r2 : float
        Reference pose of this sample [m, rad, rad].

    Returns
    -------
    tuple of 6 float
        ``ff − lp`` then ``lp`` per axis [effort units].
    """
    h0 = cs[i, S_HH]
    h1 = cs[i, S_HH + 1]
    h2 = cs[i, S_HH + 2]
    # the feed-forward, from the previous sample's Bouc-Wen state (scalars: no allocation)
    f0 = (rp[i, R_HU] * r0 + rp[i, R_HAI] * h0 + rp[i, R_HAI + 1] * h1
          + rp[i, R_HAI + 2] * h2)
    f1 = (rp[i, R_HU + 1] * r1 + rp[i, R_HAI + 3] * h0 + rp[i, R_HAI + 4] * h1
          + rp[i, R_HAI + 5] * h2)
    f2 = (rp[i, R_HU + 2] * r2 + rp[i, R_HAI + 6] * h0 + rp[i, R_HAI + 7] * h1
          + rp[i, R_HAI + 8] * h2)
    al = rp[i, R_HBW]
    be = rp[i, R_HBW + 1]
    ga = rp[i, R_HBW + 2]
    lo = rp[i, R_HVLO]
    hi = rp[i, R_HVHI]
    for a in range(3):
        o = R_HM + 3 * a
        h = cs[i, S_HH + a]
        v = min(max(rp[i, o] * r0 + rp[i, o + 1] * r1 + rp[i, o + 2] * r2 + h, lo), hi)
        dv = v - cs[i, S_HV + a]
        cs[i, S_HH + a] = bouc_wen_step(h, dv, al, be, ga)
        cs[i, S_HV + a] = v
    y0 = cs[i, S_HLP] + rp[i, R_HLP] * (f0 - cs[i, S_HLP])
    y1 = cs[i, S_HLP + 1] + rp[i, R_HLP + 1] * (f1 - cs[i, S_HLP + 1])
    y2 = cs[i, S_HLP + 2] + rp[i, R_HLP + 2] * (f2 - cs[i, S_HLP + 2])
    cs[i, S_HLP] = y0
    cs[i, S_HLP + 1] = y1
    cs[i, S_HLP + 2] = y2
    return f0 - y0, f1 - y1, f2 - y2, y0, y1, y2


@njit(cache=True, error_model="numpy")
def hysteresis_feature_series(rp: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Return :func:`hysteresis_features` over a whole reference, from rest.

    Parameters
    ----------
    rp : numpy.ndarray, shape (N_RES,)
        One packed law.
    pos : numpy.ndarray, shape (T, 3)
        Reference pose [m, rad, rad].

    Returns
    -------
    numpy.ndarray, shape (T, 6)
        Per sample ``ff − lp`` then ``lp`` of each axis [effort units], as the
        law sees them at that sample.
    """
    row = rp.reshape(1, -1)
    cs = np.zeros((1, N_CSTATE))
    out = np.empty((pos.shape[0], 6))
    for k in range(pos.shape[0]):
        f = hysteresis_features(row, 0, cs, pos[k, 0], pos[k, 1], pos[k, 2])
        for j in range(6):
            out[k, j] = f[j]
    return out


@njit(cache=True, error_model="numpy")
def residual_core(rp: np.ndarray, i: int, ax: int, q: float, qd: float, ub: float,
                  dh: float, hf: float, hl: float, ref_pos: np.ndarray, ri: int,
                  kr: int) -> float:
    """Return the linear residual effort of one axis (row ``i`` of the packed law ``rp``).

    ``scale · squash(w · x)`` with ``x`` the measured error ``q - r``, the
    velocity estimate ``qd``, the base effort ``ub`` and NDO estimate ``dh``
    of the previous sample, 1, the high- and low-passed parts ``hf`` and
    ``hl`` of the hysteresis feed-forward (:func:`hysteresis_features`; 0
    where the law has none), and the reference lookahead ``r(kr + off_m) - r(kr)`` (index
    clipped to the last sample), all SI; the weights carry the normalisation
    (:class:`baselines.LinearResidual`).

    Parameters
    ----------
    rp : numpy.ndarray, shape (n, N_RES)
    i, ax : int
        Plant row and axis.
    q, qd : float
        Measured pose [m, rad] and velocity estimate [m/s, rad/s].
    ub, dh : float
        Base effort and NDO estimate of the previous sample [effort units].
    hf, hl : float
        High- and low-passed hysteresis feed-forward of this sample [effort units].
    ref_pos : numpy.ndarray, shape (n_refs, T, 3)
    ri, kr : int
        Reference row and the current sample of it.
    """
    g = R_W + F_STRIDE * ax
    r0 = ref_pos[ri, kr, ax]
    z = (rp[i, g + F_ERR] * (q - r0) + rp[i, g + F_VEL] * qd + rp[i, g + F_UBASE] * ub
         + rp[i, g + F_DHAT] * dh + rp[i, g + F_BIAS] + rp[i, g + F_HFF] * hf
         + rp[i, g + F_HLP] * hl)
    last = ref_pos.shape[1] - 1
    for m in range(int(rp[i, R_NLA])):
        kk = min(kr + int(rp[i, R_OFF + m]), last)
        z += rp[i, g + F_LA + m] * (ref_pos[ri, kk, ax] - r0)
    if rp[i, R_SQUASH] == 0.0:
        a = tanh(z)
    else:
        a = min(max(z, -1.0), 1.0)
    return rp[i, R_SCALE + ax] * a


@njit(cache=True, error_model="numpy")
def law_step(cp: np.ndarray, q: np.ndarray, qd: np.ndarray, r: np.ndarray, rd: np.ndarray,
             rdd: np.ndarray, cs: np.ndarray, u: np.ndarray) -> None:
    """One sample of :func:`law_core` on all three axes, for a controller called from Python.

    Parameters
    ----------
    cp : numpy.ndarray, shape (N_CTRL,)
        Packed controller parameters.
    q, qd, r, rd, rdd : numpy.ndarray, shape (3,)
        Measured pose, velocity estimate, reference position, velocity and
        acceleration (SI).
    cs : numpy.ndarray, shape (N_CSTATE,)
        Controller state, advanced in place (integrals, disturbance estimate,
        base effort) exactly as the closed loop advances it.
    u : numpy.ndarray, shape (3,)
        Output: the base effort (effort units).
    """
    c = ctrl_tuple(cp)
    kind = int(c[C_KIND])
    sp = cs[S_SATPREV]
    for ax in range(3):
        ua, integ, dh = law_core(c, kind, ax, q[ax], qd[ax], r[ax], rd[ax], rdd[ax],
                                 cs[S_INT + ax], sp, cs[S_Z + ax], cs[S_DHAT + ax])
        cs[S_INT + ax] = integ
        cs[S_DHAT + ax] = dh
        cs[S_UBASE + ax] = ua
        u[ax] = ua


@njit(cache=True, error_model="numpy")
def ndo_step(cp: np.ndarray, q: np.ndarray, qd: np.ndarray, u: np.ndarray,
             cs: np.ndarray) -> None:
    """Advance the NDO state ``z`` of ``cs`` (N_CSTATE,) one sample with :func:`ndo_core`.

    ``q, qd`` (3,) are the measured pose and velocity the law saw, ``u`` (3,)
    the total effort applied over the sample.
    """
    c = ctrl_tuple(cp)
    for ax in range(3):
        cs[S_Z + ax] = ndo_core(c, ax, q[ax], qd[ax], u[ax], cs[S_Z + ax])


@njit(cache=True)
def _series_at(a: np.ndarray, i: int, k: int, ax: int) -> float:
    """Entry ``k`` of an ``(n_envs, R, 3)`` input: none (R = 0), held (R = 1) or per sample."""
    r = a.shape[1]
    if r == 0:
        return 0.0
    return a[i, 0 if r == 1 else k, ax]


@njit(cache=True, error_model="numpy")
def _closed_loop_serial(pp: np.ndarray, st: PlantState, cp: np.ndarray, rp: np.ndarray,
                cs: np.ndarray,
                ref_pos: np.ndarray, ref_vel: np.ndarray, ref_acc: np.ndarray,
                ref_idx: np.ndarray, k0: np.ndarray, n_steps: int, residual: np.ndarray,
                disturbance: np.ndarray, metric_start: np.ndarray, guard: float, acc: np.ndarray,
                rec_q_true: np.ndarray, rec_q_meas: np.ndarray, rec_u: np.ndarray,
                rec_volts: np.ndarray, rec_flags: np.ndarray, rec_dhat: np.ndarray) -> None:
    """:func:`closed_loop` one plant after the other, state in registers over the run."""
    n = pp.shape[0]
    rec = rec_q_true.shape[1] > 0
    t_ref = ref_pos.shape[1]
    la = np.empty(N_ACC)  # local copy of one plant's accumulators
    for i in range(n):
        if acc[i, A_DIVERGED] != 0.0:
            continue
        p = params_tuple(pp[i])
        c = ctrl_tuple(cp[i])
        kind = int(c[C_KIND])
        ndo = kind == KIND_SMC_NDO
        lin = rp[i, R_ON] != 0.0
        hyst = lin and rp[i, R_HYST] != 0.0
        lr0 = lr1 = lr2 = 0.0
        hf0 = hf1 = hf2 = hl0 = hl1 = hl2 = 0.0
        sx = load_state(st, i)
        rs = st.rng[i]
        in0 = cs[i, S_INT]
        in1 = cs[i, S_INT + 1]
        in2 = cs[i, S_INT + 2]
        z0 = cs[i, S_Z]
        z1 = cs[i, S_Z + 1]
        z2 = cs[i, S_Z + 2]
        dh0 = cs[i, S_DHAT]
        dh1 = cs[i, S_DHAT + 1]
        dh2 = cs[i, S_DHAT + 2]
        ub0 = cs[i, S_UBASE]
        ub1 = cs[i, S_UBASE + 1]
        ub2 = cs[i, S_UBASE + 2]
        sp = cs[i, S_SATPREV]
        ri = ref_idx[i]
        ms = metric_start[i]
        for j in range(N_ACC):
            la[j] = acc[i, j]
        for k in range(n_steps):
            kr = k0[i] + k
            if kr >= t_ref:
                kr = t_ref - 1
            r0 = ref_pos[ri, kr, 0]
            r1 = ref_pos[ri, kr, 1]
            r2 = ref_pos[ri, kr, 2]
            q0 = sx[15]
            q1 = sx[16]
            q2 = sx[17]
            v0 = sx[18]
            v1 = sx[19]
            v2 = sx[20]
            if lin:  # from the previous sample's base effort and NDO estimate
                if hyst:
                    hf0, hf1, hf2, hl0, hl1, hl2 = hysteresis_features(rp, i, cs, r0, r1, r2)
                lr0 = residual_core(rp, i, 0, q0, v0, ub0, dh0, hf0, hl0, ref_pos, ri, kr)
                lr1 = residual_core(rp, i, 1, q1, v1, ub1, dh1, hf1, hl1, ref_pos, ri, kr)
                lr2 = residual_core(rp, i, 2, q2, v2, ub2, dh2, hf2, hl2, ref_pos, ri, kr)
            ub0, in0, dh0 = law_core(c, kind, 0, q0, v0, r0, ref_vel[ri, kr, 0],
                                     ref_acc[ri, kr, 0], in0, sp, z0, dh0)
            ub1, in1, dh1 = law_core(c, kind, 1, q1, v1, r1, ref_vel[ri, kr, 1],
                                     ref_acc[ri, kr, 1], in1, sp, z1, dh1)
            ub2, in2, dh2 = law_core(c, kind, 2, q2, v2, r2, ref_vel[ri, kr, 2],
                                     ref_acc[ri, kr, 2], in2, sp, z2, dh2)
            u0 = ub0 + lr0 + _series_at(residual, i, k, 0)
            u1 = ub1 + lr1 + _series_at(residual, i, k, 1)
            u2 = ub2 + lr2 + _series_at(residual, i, k, 2)
            in_win = kr >= ms
            if in_win:
                em = q0 - r0
                et = sx[0] - r0
                la[A_SSE_MEAS] += em * em
                la[A_SSE_TRUE] += et * et
                la[A_MAX_MEAS] = max(la[A_MAX_MEAS], abs(em))
                la[A_MAX_TRUE] = max(la[A_MAX_TRUE], abs(et))
                em = q1 - r1
                et = sx[1] - r1
                la[A_SSE_MEAS + 1] += em * em
                la[A_SSE_TRUE + 1] += et * et
                la[A_MAX_MEAS + 1] = max(la[A_MAX_MEAS + 1], abs(em))
                la[A_MAX_TRUE + 1] = max(la[A_MAX_TRUE + 1], abs(et))
                em = q2 - r2
                et = sx[2] - r2
                la[A_SSE_MEAS + 2] += em * em
                la[A_SSE_TRUE + 2] += et * et
                la[A_MAX_MEAS + 2] = max(la[A_MAX_MEAS + 2], abs(em))
                la[A_MAX_TRUE + 2] = max(la[A_MAX_TRUE + 2], abs(et))
                la[A_SSU] += u0 * u0
                la[A_SSU + 1] += u1 * u1
                la[A_SSU + 2] += u2 * u2
                la[A_MAXU] = max(la[A_MAXU], abs(u0))
                la[A_MAXU + 1] = max(la[A_MAXU + 1], abs(u1))
                la[A_MAXU + 2] = max(la[A_MAXU + 2], abs(u2))
                la[A_N] += 1.0
            if rec:
                rec_q_true[i, k, 0] = sx[0]
                rec_q_true[i, k, 1] = sx[1]
                rec_q_true[i, k, 2] = sx[2]
                rec_q_meas[i, k, 0] = q0
                rec_q_meas[i, k, 1] = q1
                rec_q_meas[i, k, 2] = q2
                rec_dhat[i, k, 0] = dh0
                rec_dhat[i, k, 1] = dh1
                rec_dhat[i, k, 2] = dh2
                rec_u[i, k, 0] = u0
                rec_u[i, k, 1] = u1
                rec_u[i, k, 2] = u2
            sx, rs, f = step_core(p, sx, rs, u0 + _series_at(disturbance, i, k, 0),
                                  u1 + _series_at(disturbance, i, k, 1),
                                  u2 + _series_at(disturbance, i, k, 2))
            if ndo:
                z0 = ndo_core(c, 0, q0, v0, u0, z0)
                z1 = ndo_core(c, 1, q1, v1, u1, z1)
                z2 = ndo_core(c, 2, q2, v2, u2, z2)
            sp = 1.0 if (f & FLAG_SAT) else 0.0
            if in_win:
                if f & FLAG_SAT:
                    la[A_SAT] += 1.0
                if f & FLAG_PROBE:
                    la[A_PROBE] += 1.0
            if rec:
                rec_volts[i, k, 0] = sx[6]
                rec_volts[i, k, 1] = sx[7]
                rec_volts[i, k, 2] = sx[8]
                rec_flags[i, k] = f
            if not (abs(sx[0] - r0) <= guard and abs(sx[1] - r1) <= guard
                    and abs(sx[2] - r2) <= guard):
                la[A_DIVERGED] = 1.0
                break
        store_state(st, i, sx)
        st.rng[i] = rs
        cs[i, S_INT] = in0
        cs[i, S_INT + 1] = in1
        cs[i, S_INT + 2] = in2
        cs[i, S_Z] = z0
        cs[i, S_Z + 1] = z1
        cs[i, S_Z + 2] = z2
        cs[i, S_DHAT] = dh0
        cs[i, S_DHAT + 1] = dh1
        cs[i, S_DHAT + 2] = dh2
        cs[i, S_UBASE] = ub0
        cs[i, S_UBASE + 1] = ub1
        cs[i, S_UBASE + 2] = ub2
        cs[i, S_SATPREV] = sp
        for j in range(N_ACC):
            acc[i, j] = la[j]


@njit(cache=True, error_model="numpy")
def _closed_loop_phased(pp: np.ndarray, st: PlantState, cp: np.ndarray, rp: np.ndarray,
                cs: np.ndarray,
                ref_pos: np.ndarray, ref_vel: np.ndarray, ref_acc: np.ndarray,
                ref_idx: np.ndarray, k0: np.ndarray, n_steps: int, residual: np.ndarray,
                disturbance: np.ndarray, metric_start: np.ndarray, guard: float, acc: np.ndarray,
                rec_q_true: np.ndarray, rec_q_meas: np.ndarray, rec_u: np.ndarray,
                rec_volts: np.ndarray, rec_flags: np.ndarray, rec_dhat: np.ndarray) -> None:
    """:func:`closed_loop` sample by sample across the batch, in two phases.

    For each sample, first every plant's control law (the ``tanh`` calls of
    independent plants overlap on the CPU), then every plant's step. Each plant
    does exactly the operations of :func:`_closed_loop_serial` in the same
    order, so the numbers are identical; only the interleaving differs.
    """
    n = pp.shape[0]
    rec = rec_q_true.shape[1] > 0
    t_ref = ref_pos.shape[1]
    uu = np.empty((n, 3))
    lres = np.zeros((n, 3))  # linear residual of each plant (stays 0 where the law is off)
    for k in range(n_steps):
        for i in range(n):  # phase 1: control law, pre-step metrics and records
            if acc[i, A_DIVERGED] != 0.0:
                continue
            c = ctrl_row(cp, i)
            kind = int(c[C_KIND])
            kr = min(k0[i] + k, t_ref - 1)
            ri = ref_idx[i]
            sp = cs[i, S_SATPREV]
            if rp[i, R_ON] != 0.0:  # from the previous sample's base effort and NDO estimate
                hf = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                if rp[i, R_HYST] != 0.0:
                    hf = hysteresis_features(rp, i, cs, ref_pos[ri, kr, 0], ref_pos[ri, kr, 1],
                                             ref_pos[ri, kr, 2])
                for ax in range(3):
                    lres[i, ax] = residual_core(rp, i, ax, st.q_meas[i, ax], st.vel[i, ax],
                                                cs[i, S_UBASE + ax], cs[i, S_DHAT + ax],
                                                hf[ax], hf[3 + ax], ref_pos, ri, kr)
            # axes written out (constant axis index): the parameter tuple stays unmaterialised
            u, integ, dh = law_core(c, kind, 0, st.q_meas[i, 0], st.vel[i, 0],
                                    ref_pos[ri, kr, 0], ref_vel[ri, kr, 0], ref_acc[ri, kr, 0],
                                    cs[i, S_INT], sp, cs[i, S_Z], cs[i, S_DHAT])
            cs[i, S_INT] = integ
            cs[i, S_DHAT] = dh
            cs[i, S_UBASE] = u
            uu[i, 0] = u + lres[i, 0] + _series_at(residual, i, k, 0)
            u, integ, dh = law_core(c, kind, 1, st.q_meas[i, 1], st.vel[i, 1],
                                    ref_pos[ri, kr, 1], ref_vel[ri, kr, 1], ref_acc[ri, kr, 1],
                                    cs[i, S_INT + 1], sp, cs[i, S_Z + 1], cs[i, S_DHAT + 1])
            cs[i, S_INT + 1] = integ
            cs[i, S_DHAT + 1] = dh
            cs[i, S_UBASE + 1] = u
            uu[i, 1] = u + lres[i, 1] + _series_at(residual, i, k, 1)
            u, integ, dh = law_core(c, kind, 2, st.q_meas[i, 2], st.vel[i, 2],
                                    ref_pos[ri, kr, 2], ref_vel[ri, kr, 2], ref_acc[ri, kr, 2],
                                    cs[i, S_INT + 2], sp, cs[i, S_Z + 2], cs[i, S_DHAT + 2])
            cs[i, S_INT + 2] = integ
            cs[i, S_DHAT + 2] = dh
            cs[i, S_UBASE + 2] = u
            uu[i, 2] = u + lres[i, 2] + _series_at(residual, i, k, 2)
            if kr >= metric_start[i]:
                for ax in range(3):
                    r = ref_pos[ri, kr, ax]
                    em = st.q_meas[i, ax] - r
                    et = st.x[i, ax] - r
                    acc[i, A_SSE_MEAS + ax] += em * em
                    acc[i, A_SSE_TRUE + ax] += et * et
                    acc[i, A_MAX_MEAS + ax] = max(acc[i, A_MAX_MEAS + ax], abs(em))
                    acc[i, A_MAX_TRUE + ax] = max(acc[i, A_MAX_TRUE + ax], abs(et))
                for ax in range(3):
                    u = uu[i, ax]
                    acc[i, A_SSU + ax] += u * u
                for ax in range(3):
                    acc[i, A_MAXU + ax] = max(acc[i, A_MAXU + ax], abs(uu[i, ax]))
                acc[i, A_N] += 1.0
            if rec:
                for ax in range(3):
                    rec_q_true[i, k, ax] = st.x[i, ax]
                    rec_q_meas[i, k, ax] = st.q_meas[i, ax]
                    rec_dhat[i, k, ax] = cs[i, S_DHAT + ax]
                    rec_u[i, k, ax] = uu[i, ax]
        for i in range(n):  # phase 2: plant step, observer, flags, guard
            if acc[i, A_DIVERGED] != 0.0:
                continue
            p = params_row(pp, i)
            sx = load_state(st, i)
            u0 = uu[i, 0]
            u1 = uu[i, 1]
            u2 = uu[i, 2]
            sx2, rs, f = step_core(p, sx, st.rng[i], u0 + _series_at(disturbance, i, k, 0),
                                   u1 + _series_at(disturbance, i, k, 1),
                                   u2 + _series_at(disturbance, i, k, 2))
            st.rng[i] = rs
            store_state(st, i, sx2)
            if cp[i, C_KIND] == KIND_SMC_NDO:
                c = ctrl_row(cp, i)
                cs[i, S_Z] = ndo_core(c, 0, sx[15], sx[18], u0, cs[i, S_Z])
                cs[i, S_Z + 1] = ndo_core(c, 1, sx[16], sx[19], u1, cs[i, S_Z + 1])
                cs[i, S_Z + 2] = ndo_core(c, 2, sx[17], sx[20], u2, cs[i, S_Z + 2])
            cs[i, S_SATPREV] = 1.0 if (f & FLAG_SAT) else 0.0
            kr = min(k0[i] + k, t_ref - 1)
            if kr >= metric_start[i]:
                if f & FLAG_SAT:
                    acc[i, A_SAT] += 1.0
                if f & FLAG_PROBE:
                    acc[i, A_PROBE] += 1.0
            if rec:
                rec_volts[i, k, 0] = sx2[6]
                rec_volts[i, k, 1] = sx2[7]
                rec_volts[i, k, 2] = sx2[8]
                rec_flags[i, k] = f
            ri = ref_idx[i]
            if not (abs(sx2[0] - ref_pos[ri, kr, 0]) <= guard
                    and abs(sx2[1] - ref_pos[ri, kr, 1]) <= guard
                    and abs(sx2[2] - ref_pos[ri, kr, 2]) <= guard):
                acc[i, A_DIVERGED] = 1.0


@njit(cache=True, error_model="numpy")
def closed_loop(pp: np.ndarray, st: PlantState, cp: np.ndarray, rp: np.ndarray,
                cs: np.ndarray,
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
    rp : numpy.ndarray, shape (n_envs, N_RES)
        Packed linear residual laws (:func:`residual_core`; rows of zeros: none).
        Its effort is part of the controller's (the NDO sees it).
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
    if not use_phased(pp.shape[0], n_steps):
        _closed_loop_serial(pp, st, cp, rp, cs, ref_pos, ref_vel, ref_acc, ref_idx, k0, n_steps,
                            residual, disturbance, metric_start, guard, acc, rec_q_true,
                            rec_q_meas, rec_u, rec_volts, rec_flags, rec_dhat)
    else:
        _closed_loop_phased(pp, st, cp, rp, cs, ref_pos, ref_vel, ref_acc, ref_idx, k0, n_steps,
                            residual, disturbance, metric_start, guard, acc, rec_q_true,
                            rec_q_meas, rec_u, rec_volts, rec_flags, rec_dhat)


# inlined into its caller: a call level more costs about 1 µs per env step (its 20 array
# arguments handed on once more), a sixth of a single env's compiled step
@njit(cache=True, error_model="numpy", inline="always")
def closed_loop_window(pp: np.ndarray, st: PlantState, cp: np.ndarray, rp: np.ndarray,
                       cs: np.ndarray, ref_pos: np.ndarray, ref_vel: np.ndarray,
                       ref_acc: np.ndarray, ref_idx: np.ndarray, k0: np.ndarray, n_steps: int,
                       residual: np.ndarray, guard: float, acc: np.ndarray) -> None:
    """:func:`closed_loop` over one agent step's window: a held residual, nothing recorded.

    No disturbance, every sample of the window in the running metrics
    ``acc`` (the caller decides which windows count), no records. The
    arguments are those of :func:`closed_loop`; ``residual`` has shape
    (n_envs, 1, 3) [effort units].
    """
    n = pp.shape[0]
    none3 = np.zeros((n, 0, 3))  # no disturbance, no records
    closed_loop(pp, st, cp, rp, cs, ref_pos, ref_vel, ref_acc, ref_idx, k0, n_steps, residual,
                none3, np.zeros(n, dtype=np.int64), guard, acc, none3, none3, none3, none3,
                np.zeros((n, 0), dtype=np.int8), none3)
