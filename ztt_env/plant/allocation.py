"""The effort-to-voltage allocation and the piezo's stroke gains (MODEL.md §2.2–2.3)."""

from __future__ import annotations

import numpy as np

from ztt_env.params import StageParams
from ztt_env.plant.packing import bouc_wen_span

__all__ = ["stroke_rho", "small_signal_stroke_per_volt", "allocation_matrix"]


def stroke_rho(p: StageParams) -> float:
    """Return the Bouc–Wen stroke rescaling ρ [-] (MODEL.md §2.3; 1 with hysteresis off).

    ρ is the span of ``v - h`` over a settled full ``v_min``–``v_max`` cycle
    divided by that voltage range, so that the full cycle keeps the stroke
    ``stroke_per_volt · (v_max - v_min)``.
    """
    if not p.hysteresis:
        return 1.0
    return bouc_wen_span(p.bw_alpha, p.bw_beta, p.bw_gamma, p.v_min, p.v_max) / (
        p.v_max - p.v_min)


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

    ``A = Jinv · diag(G0) / d_p`` (MODEL.md §2.2). With hysteresis on, the
    small-signal gain of the chain is then ``(1 - α) / ρ`` = 0.817 of ``G0``
    (:func:`small_signal_stroke_per_volt`), so a small-signal identification
    of the simulated stage finds numerators 0.817 of the paper's. ztt keeps
    MODEL.md's ``d_p`` here: allocating with the small-signal gain instead
    (so that the identified gain equals ``G0``) makes the plant's gain exceed
    the controllers' nominal model at large signal, and the SMC and SMC-NDO
    laws, which cancel the model stiffness ``k x1``, then diverge on the
    spiral (measured).
    """
    return (1.0 / float(p.stroke_per_volt)) * np.asarray(p.jinv) @ np.diag(p.dc_gain)

