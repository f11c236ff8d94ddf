"""Pack :class:`~ztt_env.params.StageParams` into a flat array for the kernels.

Everything the compiled step needs that can be computed once is computed here:
the allocation matrix, ``J_true``, the exact zero-order-hold modal matrices,
the probe geometry and its inverse, the Bouc–Wen stroke rescaling ρ and the
filter coefficients. A batch of plants is a ``(n_envs, N_PARAMS)`` array, so
each plant of a batch may have its own (e.g. randomised) parameters.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import scipy.linalg
from numba import njit

from ztt_env.params import StageParams
from ztt_env.slots import Slots

__all__ = ["N_PARAMS", "pack_params", "pack_batch", "bouc_wen_span", "stroke_rho",
           "small_signal_stroke_per_volt", "allocation_matrix", "zoh_axis"]

# Index layout of the packed vector: one slot per line with its size, offsets generated.
_P = Slots()
I_A = _P.add(9)  # allocation matrix A (3x3, row-major): v - v_bias = A u   [V / effort unit]
I_VBIAS = _P.add()
I_VMIN = _P.add()
I_VMAX = _P.add()
I_LAG_A = _P.add()  # amplifier lag coefficient a = 1 - exp(-2 pi f dt)
I_BW_ALPHA = _P.add()
I_BW_BETA = _P.add()
I_BW_GAMMA = _P.add()
I_STROKE = _P.add()  # d_p / rho   [m/V]
I_JTRUE = _P.add(9)  # J_true (3x3, row-major)  [m or rad per m of actuator]
I_PHI = _P.add(12)  # per axis 2x2 ZOH state matrix (row-major), 3 x 4
I_GAM = _P.add(6)  # per axis 2x1 ZOH input vector, 3 x 2
I_GAP0 = _P.add()
I_RANGE = _P.add()
I_LSB = _P.add()
I_NOISE = _P.add()
I_M = _P.add(9)  # probe geometry (3x3): gap - gap0 = M q
I_MINV = _P.add(9)  # inverse of M
I_VEL_A = _P.add()  # velocity low-pass coefficient
I_DT = _P.add()
I_SW_HYST = _P.add()
I_SW_CLIP = _P.add()
I_SW_LAG = _P.add()
I_SW_NOISE = _P.add()
I_SW_QUANT = _P.add()
I_SW_PCLIP = _P.add()
I_SW_VFILT = _P.add()
I_QMAX = _P.add()  # top ADC code (2**bits - 1)
# Derived constants (computed once here so the step does not divide).
I_INV_LSB = _P.add()  # 1 / adc_lsb   [1/m]
I_INV_DT = _P.add()  # 1 / dt   [1/s]
N_PARAMS = _P.size


@njit(cache=True)
def bouc_wen_span(alpha: float, beta: float, gamma: float, v_lo: float, v_hi: float,
                  n_per_sweep: int = 20000, n_cycles: int = 4) -> float:
    """Return the span of ``v - h`` over a settled full ``v_lo``–``v_hi`` cycle [V].

    The discrete Bouc–Wen law is swept up and down ``n_cycles`` times in steps
    of ``(v_hi - v_lo) / n_per_sweep`` volts, starting at mid-range with
    ``h = 0``; the span on the last cycle is returned. Dividing it by
    ``v_hi - v_lo`` gives the stroke rescaling ρ of docs/model.md §2.3.
    """
    dv = (v_hi - v_lo) / n_per_sweep
    v = 0.5 * (v_lo + v_hi)
    h = 0.0
    top = 0.0
    bottom = 0.0
    # first half sweep up from the middle, then full cycles
    for c in range(n_cycles):
        steps_up = n_per_sweep // 2 if c == 0 else n_per_sweep
        for _ in range(steps_up):
            h = h + alpha * dv - beta * dv * h - gamma * dv * abs(h)
            v += dv
        top = v - h
        for _ in range(n_per_sweep):
            d = -dv
            h = h + alpha * d - beta * dv * h - gamma * d * abs(h)
            v += d
        bottom = v - h
    return top - bottom


@lru_cache(maxsize=256)
def _rho(alpha: float, beta: float, gamma: float, v_lo: float, v_hi: float) -> float:
    """Stroke rescaling ρ (a pure function of the Bouc–Wen law, so it is cached)."""
    return bouc_wen_span(alpha, beta, gamma, v_lo, v_hi) / (v_hi - v_lo)


def stroke_rho(p: StageParams) -> float:
    """Return the Bouc–Wen stroke rescaling ρ [-] (docs/model.md §2.3; 1 with hysteresis off).

    ρ is the span of ``v - h`` over a settled full ``v_min``–``v_max`` cycle
    divided by that voltage range, so that the full cycle keeps the stroke
    ``stroke_per_volt · (v_max - v_min)``.
    """
    if not p.hysteresis:
        return 1.0
    return _rho(float(p.bw_alpha), float(p.bw_beta), float(p.bw_gamma), float(p.v_min),
                float(p.v_max))


def small_signal_stroke_per_volt(p: StageParams) -> float:
    """Return the piezo's small-signal stroke per volt ``d_ss`` [m/V].

    About a point with ``h = 0`` the discrete Bouc–Wen law gives
    ``dh/dv = α``, so the incremental stroke is ``d_p (1 - α) / ρ``
    (0.735 µm/V by default, 0.817 of ``d_p``); with hysteresis off it is
    ``d_p``. This is the gain a small-signal identification sees.
    """
    if not p.hysteresis:
        return float(p.stroke_per_volt)
    return float(p.stroke_per_volt) * (1.0 - p.bw_alpha) / stroke_rho(p)


def allocation_matrix(p: StageParams) -> np.ndarray:
    """Return the allocation ``A`` (3, 3) [V / effort unit]: ``v = v_bias + A u``.

    ``A = Jinv · diag(G0) / d_p`` (docs/model.md §2.2). With hysteresis on, the
    small-signal gain of the chain is then ``(1 - α) / ρ`` = 0.817 of ``G0``
    (:func:`small_signal_stroke_per_volt`), so a small-signal identification
    of the simulated stage finds numerators 0.817 of the paper's. ztt keeps
    docs/model.md's ``d_p`` here: allocating with the small-signal gain instead
    (so that the identified gain equals ``G0``) makes the plant's gain exceed
    the controllers' nominal model at large signal, and the SMC and SMC-NDO
    laws, which cancel the model stiffness ``k x1``, then diverge on the
    spiral (measured).
    """
    return (1.0 / float(p.stroke_per_volt)) * np.asarray(p.jinv) @ np.diag(p.dc_gain)


@lru_cache(maxsize=1024)
def zoh_axis(omega: float, zeta: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the ZOH discretisation ``(Φ, Γ)`` of one axis's mode (read-only arrays).

    Cached: the matrix exponential is most of the cost of packing a plant, and
    batches pack the same plants again.
    """
    a = np.array([[0.0, 1.0], [-omega * omega, -2.0 * zeta * omega]])
    b = np.array([[0.0], [omega * omega]])
    big = np.zeros((3, 3))
    big[:2, :2] = a * dt
    big[:2, 2:] = b * dt
    e = scipy.linalg.expm(big)
    phi, gam = e[:2, :2].copy(), e[:2, 2].copy()
    phi.flags.writeable = False
    gam.flags.writeable = False
    return phi, gam


def pack_params(p: StageParams) -> np.ndarray:
    """Pack one parameter object into a float64 vector of length ``N_PARAMS``.

    Parameters
    ----------
    p : StageParams
        The stage parameters.

    Returns
    -------
    numpy.ndarray, shape (N_PARAMS,)
    """
    if not isinstance(p, StageParams):
        raise ValueError(f"expected StageParams, got {type(p).__name__}")
    out = np.zeros(N_PARAMS)
    out[I_A:I_A + 9] = allocation_matrix(p).ravel()
    out[I_VBIAS] = p.v_bias
    out[I_VMIN] = p.v_min
    out[I_VMAX] = p.v_max
    out[I_LAG_A] = 1.0 - math.exp(-2.0 * math.pi * p.amp_lag_hz * p.dt)
    out[I_BW_ALPHA] = p.bw_alpha
    out[I_BW_BETA] = p.bw_beta
    out[I_BW_GAMMA] = p.bw_gamma
    out[I_STROKE] = p.stroke_per_volt / stroke_rho(p)
    out[I_JTRUE:I_JTRUE + 9] = p.j_true.ravel()
    for ax in range(3):
        phi, gam = zoh_axis(p.omega[ax], p.zeta[ax], p.dt)
        out[I_PHI + 4 * ax:I_PHI + 4 * ax + 4] = phi.ravel()
        out[I_GAM + 2 * ax:I_GAM + 2 * ax + 2] = gam
    out[I_GAP0] = p.gap0
    out[I_RANGE] = p.probe_range
    out[I_LSB] = p.adc_lsb
    out[I_NOISE] = p.noise_std
    geom = p.probe_geometry
    out[I_M:I_M + 9] = geom.ravel()
    out[I_MINV:I_MINV + 9] = np.linalg.inv(geom).ravel()
    out[I_VEL_A] = 1.0 - math.exp(-2.0 * math.pi * p.vel_cutoff_hz * p.dt)
    out[I_DT] = p.dt
    out[I_SW_HYST] = float(p.hysteresis)
    out[I_SW_CLIP] = float(p.amplifier_clip)
    out[I_SW_LAG] = float(p.amplifier_lag)
    out[I_SW_NOISE] = float(p.sensor_noise)
    out[I_SW_QUANT] = float(p.quantization)
    out[I_SW_PCLIP] = float(p.probe_clip)
    out[I_SW_VFILT] = float(p.velocity_filter)
    out[I_QMAX] = float(2 ** int(p.adc_bits) - 1)
    with np.errstate(divide="ignore"):
        out[I_INV_LSB] = np.float64(1.0) / np.float64(p.adc_lsb)
        out[I_INV_DT] = np.float64(1.0) / np.float64(p.dt)
    return out


def pack_batch(params: StageParams | list[StageParams] | tuple[StageParams, ...],
               n_envs: int | None = None) -> np.ndarray:
    """Pack one or many parameter objects into a ``(n_envs, N_PARAMS)`` array.

    Parameters
    ----------
    params : StageParams or sequence of StageParams
        One object (repeated ``n_envs`` times) or one per plant.
    n_envs : int, optional
        Batch size when ``params`` is a single object (default 1).

    Returns
    -------
    numpy.ndarray, shape (n_envs, N_PARAMS)
    """
    if isinstance(params, StageParams):
        n = 1 if n_envs is None else int(n_envs)
        if n < 1:
            raise ValueError(f"n_envs={n_envs!r} must be >= 1")
        return np.tile(pack_params(params), (n, 1))
    plist = list(params)
    if n_envs is not None and len(plist) != n_envs:
        raise ValueError(f"got {len(plist)} parameter objects for n_envs={n_envs}")
    if not plist:
        raise ValueError("params must not be empty")
    packed: dict[int, np.ndarray] = {}  # the same object is packed once
    for p in plist:
        if id(p) not in packed:
            packed[id(p)] = pack_params(p)
    return np.stack([packed[id(p)] for p in plist])
