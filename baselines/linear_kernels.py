"""The compiled parts of the linear residual law that do not depend on its base.

The law itself (:mod:`baselines.linear_law`) is built on a base law's step;
what it adds is here: the layout of its packed block (``R_*``, ``F_*``,
:data:`N_RES`) and of its state (``L_*``), the nominal inverse-hysteresis
feed-forward (:func:`hysteresis_features`) and one axis of the residual
(:func:`residual_axis`). Every function takes the law's packed row ``p`` (a
tuple) and the offset ``o`` of the block in it; each is inlined into the
law's step (numba's ``inline="always"``): a call would copy the whole tuple,
some 120 floats, at every sample.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from ztt_env.loop.kernels import tanh
from ztt_env.plant.kernel import bouc_wen_step
from ztt_env.slots import Slots

__all__ = ["N_RES", "MAX_LOOKAHEAD", "N_LIN_STATE", "hysteresis_features",
           "hysteresis_feature_series", "residual_axis"]

#: Most lookahead samples of the linear residual law.
MAX_LOOKAHEAD = 8
if MAX_LOOKAHEAD != 8:  # residual_axis writes the lookahead out, term by term
    raise ImportError("baselines.linear_kernels.residual_axis is out of date with MAX_LOOKAHEAD")

# The packed block (per plant, N_RES, after the base law's row).
_R = Slots()
R_ON = _R.add()  # 1: the law is packed (a row of zeros: none)
R_SQUASH = _R.add()  # 0: tanh, 1: clip to [-1, 1]
R_NLA = _R.add()  # lookahead samples used (<= MAX_LOOKAHEAD)
R_SCALE = _R.add(3)  # bound per axis [effort units]
R_OFF = _R.add(MAX_LOOKAHEAD)  # lookahead offsets [plant samples]
# the nominal inverse-hysteresis feed-forward (hysteresis_features; nominal plant)
R_HYST = _R.add()  # 1: it runs
R_HM = _R.add(9)  # 3x3 row-major: reference pose -> inverse's voltage ρ A diag(1/G0) [V/(m, rad)]
R_HAI = _R.add(9)  # 3x3 row-major: A^-1, voltage -> effort [effort units/V]
R_HU = _R.add(3)  # (ρ - 1) / G0 per axis [effort units/(m, rad)]
R_HBW = _R.add(3)  # Bouc-Wen α [-], β, γ [1/V]
R_HVLO = _R.add()  # amplifier range relative to the bias: low, high [V]
R_HVHI = _R.add()
R_HLP = _R.add(3)  # low-pass coefficient 1 - exp(-ω_c dt) per axis [-]
# per-axis weight blocks (SI: the normalisation is folded in when packing): measured error,
# velocity estimate, last base effort, last disturbance estimate, bias, the high- and
# low-passed parts of the hysteresis feed-forward, then the lookahead
_F = Slots()
F_ERR = _F.add()
F_VEL = _F.add()
F_UBASE = _F.add()
F_DHAT = _F.add()
F_BIAS = _F.add()
F_HFF = _F.add()
F_HLP = _F.add()
F_LA = _F.add(MAX_LOOKAHEAD)
F_STRIDE = _F.size
R_W = _R.add(3 * F_STRIDE)
N_RES = _R.size

# The law's state (after the base law's): the base's outputs of the last sample, then the
# hysteresis feed-forward's state
_L = Slots()
L_UBASE = _L.add(3)  # the base effort of the last sample [effort units]
L_DHAT = _L.add(3)  # the base's disturbance estimate of the last sample [effort units]
L_HH = _L.add(3)  # Bouc-Wen state of the nominal inverse, per actuator [V]
L_HV = _L.add(3)  # its last voltage, per actuator, relative to the bias [V]
L_HLP = _L.add(3)  # the low-passed feed-forward, per axis [effort units]
N_LIN_STATE = _L.size


@njit(cache=True, error_model="numpy", inline="always")
def _inverse_voltage(p: tuple, o: int, a: int, r0: float, r1: float, r2: float, h: float,
                     v_prev: float) -> tuple[float, float]:
    """Return actuator ``a``'s new nominal Bouc-Wen state and inverse voltage [V]."""
    m = o + R_HM + 3 * a
    v = min(max(p[m] * r0 + p[m + 1] * r1 + p[m + 2] * r2 + h, p[o + R_HVLO]), p[o + R_HVHI])
    dv = v - v_prev
    return bouc_wen_step(h, dv, p[o + R_HBW], p[o + R_HBW + 1], p[o + R_HBW + 2]), v


@njit(cache=True, error_model="numpy", inline="always")
def hysteresis_features(p: tuple, o: int, hs: tuple, r0: float, r1: float,
                        r2: float) -> tuple[tuple, tuple]:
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
    through a first-order low-pass (coefficient ``p[o + R_HLP + ax]``). The
    features are ``ff − lp`` and ``lp`` (two nearly uncorrelated inputs, where
    ``ff`` and ``lp`` are nearly collinear).

    Parameters
    ----------
    p : tuple of float
        The law's packed row; its block starts at ``o``.
    o : int
        Offset of the block in ``p``.
    hs : tuple of 9 float
        State: ``ĥ`` (3), the last voltages (3) and ``lp`` (3) (zeros: at rest
        at the bias).
    r0, r1, r2 : float
        Reference pose of this sample [m, rad, rad].

    Returns
    -------
    tuple
        The features, ``ff − lp`` then ``lp`` per axis [effort units], and the
        new state.
    """
    h0, h1, h2 = hs[0], hs[1], hs[2]
    hu = o + R_HU
    ai = o + R_HAI
    # the feed-forward, from the previous sample's Bouc-Wen state
    f0 = p[hu] * r0 + p[ai] * h0 + p[ai + 1] * h1 + p[ai + 2] * h2
    f1 = p[hu + 1] * r1 + p[ai + 3] * h0 + p[ai + 4] * h1 + p[ai + 5] * h2
    f2 = p[hu + 2] * r2 + p[ai + 6] * h0 + p[ai + 7] * h1 + p[ai + 8] * h2
    n0, v0 = _inverse_voltage(p, o, 0, r0, r1, r2, h0, hs[3])
    n1, v1 = _inverse_voltage(p, o, 1, r0, r1, r2, h1, hs[4])
    n2, v2 = _inverse_voltage(p, o, 2, r0, r1, r2, h2, hs[5])
    lp = o + R_HLP
    y0 = hs[6] + p[lp] * (f0 - hs[6])
    y1 = hs[7] + p[lp + 1] * (f1 - hs[7])
    y2 = hs[8] + p[lp + 2] * (f2 - hs[8])
    return (f0 - y0, f1 - y1, f2 - y2, y0, y1, y2), (n0, n1, n2, v0, v1, v2, y0, y1, y2)


@njit(cache=True, error_model="numpy")
def hysteresis_feature_series(rp: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Return :func:`hysteresis_features` over a whole reference, from rest.

    Parameters
    ----------
    rp : numpy.ndarray, shape (N_RES,)
        One packed block.
    pos : numpy.ndarray, shape (T, 3)
        Reference pose [m, rad, rad].

    Returns
    -------
    numpy.ndarray, shape (T, 6)
        Per sample ``ff − lp`` then ``lp`` of each axis [effort units], as the
        law sees them at that sample.
    """
    p = to_fixed_tuple(rp, N_RES)
    hs = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    out = np.empty((pos.shape[0], 6))
    for k in range(pos.shape[0]):
        f, hs = hysteresis_features(p, 0, hs, pos[k, 0], pos[k, 1], pos[k, 2])
        for j in range(6):
            out[k, j] = f[j]
    return out


@njit(cache=True, error_model="numpy", inline="always")
def _lookahead(p: tuple, o: int, g: int, m: int, ref_pos: np.ndarray, ri: int, kr: int,
               ax: int, r0: float) -> float:
    """Return lookahead term ``m`` of one axis: ``w_m (r(kr + off_m) - r0)`` (index clipped)."""
    kk = min(kr + int(p[o + R_OFF + m]), ref_pos.shape[1] - 1)
    return p[g + F_LA + m] * (ref_pos[ri, kk, ax] - r0)


@njit(cache=True, error_model="numpy", inline="always")
def residual_axis(p: tuple, o: int, ax: int, q: float, qd: float, ub: float, dh: float,
                  hf: float, hl: float, ref_pos: np.ndarray, ri: int, kr: int) -> float:
    """Return the linear residual effort of one axis [effort units].

    ``scale · squash(w · x)`` with ``x`` the measured error ``q - r``, the
    velocity estimate ``qd``, the base effort ``ub`` and disturbance estimate
    ``dh`` of the previous sample, 1, the high- and low-passed parts ``hf``
    and ``hl`` of the hysteresis feed-forward (:func:`hysteresis_features`; 0
    where the law has none), and the reference lookahead ``r(kr + off_m) -
    r(kr)`` (index clipped to the last sample), all SI; the weights carry the
    normalisation (:class:`baselines.LinearResidual`).

    Parameters
    ----------
    p : tuple of float
        The law's packed row; its block starts at ``o``.
    o, ax : int
        Offset of the block, and axis.
    q, qd : float
        Measured pose [m, rad] and velocity estimate [m/s, rad/s].
    ub, dh : float
        Base effort and disturbance estimate of the previous sample [effort units].
    hf, hl : float
        High- and low-passed hysteresis feed-forward of this sample [effort units].
    ref_pos : numpy.ndarray, shape (n_refs, T, 3)
    ri, kr : int
        Reference row and the current sample of it.
    """
    g = o + R_W + F_STRIDE * ax
    r0 = ref_pos[ri, kr, ax]
    z = (p[g + F_ERR] * (q - r0) + p[g + F_VEL] * qd + p[g + F_UBASE] * ub
         + p[g + F_DHAT] * dh + p[g + F_BIAS] + p[g + F_HFF] * hf + p[g + F_HLP] * hl)
    # the lookahead written out, sample by sample: each index into the tuple ``p`` is then a
    # constant (a loop's would copy the whole tuple to memory at every call)
    nla = int(p[o + R_NLA])
    if nla > 0:
        z += _lookahead(p, o, g, 0, ref_pos, ri, kr, ax, r0)
    if nla > 1:
        z += _lookahead(p, o, g, 1, ref_pos, ri, kr, ax, r0)
    if nla > 2:
        z += _lookahead(p, o, g, 2, ref_pos, ri, kr, ax, r0)
    if nla > 3:
        z += _lookahead(p, o, g, 3, ref_pos, ri, kr, ax, r0)
    if nla > 4:
        z += _lookahead(p, o, g, 4, ref_pos, ri, kr, ax, r0)
    if nla > 5:
        z += _lookahead(p, o, g, 5, ref_pos, ri, kr, ax, r0)
    if nla > 6:
        z += _lookahead(p, o, g, 6, ref_pos, ri, kr, ax, r0)
    if nla > 7:
        z += _lookahead(p, o, g, 7, ref_pos, ri, kr, ax, r0)
    if p[o + R_SQUASH] == 0.0:
        a = tanh(z)
    else:
        a = min(max(z, -1.0), 1.0)
    return p[o + R_SCALE + ax] * a
