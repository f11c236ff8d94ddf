"""The linear start of a twin's fit: the 3×3 frequency response of the multisine segment.

The multisine's periods are averaged (the first two, the fade-in and its transient, and
the last, faded out, left out); at each
excited line ``k`` of actuator ``a`` the response of axis ``i`` is ``Y_i(k) / V_a(k)``.
Each axis's mode is one discrete second-order system, the exact zero-order-hold
discretisation the simulator runs (:func:`mode_response`), so every column of a row shares
its poles: per axis, ω and ζ are fitted by variable projection (the three column gains are
linear given the poles) on all the row's lines. The column gains are the small-signal
static gains ``K`` (pose per volt) from which :func:`gains_and_coupling` solves the per-axis
``G0`` and the coupling matrix of :class:`ztt_env.StageParams`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from ztt_env.params import StageParams
from ztt_env.plant import small_signal_stroke_per_volt, zoh_axis
from ztt_env.twin.design import MULTISINE_PERIOD_S, multisine_lines

__all__ = ["FRF", "frf", "mode_response", "LinearStart", "fit_linear", "gains_and_coupling"]


@dataclass(frozen=True)
class FRF:
    """The frequency response of a multisine segment.

    Attributes
    ----------
    f : numpy.ndarray, shape (3, n_lines)
        Lines of each actuator [Hz].
    h : numpy.ndarray of complex, shape (3, 3, n_lines)
        ``h[i, a, l]``: pose of axis ``i`` per volt of actuator ``a`` at line
        ``f[a, l]`` [m/V or rad/V].
    """

    f: np.ndarray
    h: np.ndarray


def frf(volts: np.ndarray, pose: np.ndarray, bounds: tuple[int, int], dt: float) -> FRF:
    """Return the FRF of the multisine segment ``[start, stop)`` of a record.

    Parameters
    ----------
    volts, pose : numpy.ndarray, shape (n, 3)
        Amplifier inputs [V] and pose [m, rad] of the whole record.
    bounds : (int, int)
        The multisine segment.
    dt : float
        Sample period [s].
    """
    per = int(round(MULTISINE_PERIOD_S / dt))
    a, b = bounds
    n_per = (b - a) // per
    # out: the faded first period, the next (the transient of the slowest mode the design
    # allows, 1 / (zeta omega) < 0.1 s, decays by e^-10 in it) and the faded last one
    keep = slice(a + 2 * per, a + (n_per - 1) * per)
    v = volts[keep].reshape(n_per - 3, per, 3).mean(axis=0)
    y = pose[keep].reshape(n_per - 3, per, 3).mean(axis=0)
    vf = np.fft.rfft(v - v.mean(axis=0), axis=0)
    yf = np.fft.rfft(y - y.mean(axis=0), axis=0)
    lines = multisine_lines(dt)
    h = np.empty((3, 3, lines.shape[1]), dtype=complex)
    for act in range(3):
        h[:, act, :] = (yf[lines[act]] / vf[lines[act], act][:, None]).T
    return FRF(f=lines / MULTISINE_PERIOD_S, h=h)


def mode_response(f: np.ndarray, omega: float, zeta: float, dt: float) -> np.ndarray:
    """Return the simulator's discrete mode at ``f`` [Hz]: quasi-static input to pose.

    ``c (zI - Φ)⁻¹ Γ`` of the exact ZOH discretisation ``(Φ, Γ)`` of
    ``ω² / (s² + 2ζω s + ω²)`` that the plant steps (:func:`ztt_env.plant.zoh_axis`), with
    its timing (the input over ``[t_k, t_{k+1})`` moves the pose at ``t_{k+1}``); 1 at DC.
    """
    phi, gam = zoh_axis(float(omega), float(zeta), float(dt))
    z = np.exp(2j * np.pi * np.asarray(f) * dt)
    det = (z - phi[0, 0]) * (z - phi[1, 1]) - phi[0, 1] * phi[1, 0]
    return ((z - phi[1, 1]) * gam[0] + phi[0, 1] * gam[1]) / det


@dataclass(frozen=True)
class LinearStart:
    """The linear estimate a grey-box fit starts from.

    Attributes
    ----------
    omega, zeta : numpy.ndarray, shape (3,)
        Per axis [rad/s] and [-].
    gain : numpy.ndarray, shape (3, 3)
        Small-signal static gain from volts to pose [m/V, rad/V].
    """

    omega: np.ndarray
    zeta: np.ndarray
    gain: np.ndarray


def fit_linear(resp: FRF, dt: float) -> LinearStart:
    """Fit one mode per axis with a gain per column to an FRF (variable projection)."""
    omega, zeta, gain = np.empty(3), np.empty(3), np.empty((3, 3))
    for i in range(3):
        h = resp.h[i]

        def basis(th: np.ndarray, h: np.ndarray = h) -> tuple[np.ndarray, np.ndarray]:
            m = [mode_response(resp.f[a], np.exp(th[0]), np.exp(th[1]), dt) for a in range(3)]
            g = np.array([np.real(np.vdot(m[a], h[a])) / np.real(np.vdot(m[a], m[a]))
                          for a in range(3)])
            r = np.concatenate([g[a] * m[a] - h[a] for a in range(3)])
            return np.concatenate([r.real, r.imag]), g

        a_peak, l_peak = np.unravel_index(int(np.argmax(np.abs(h))), h.shape)
        w0 = 2.0 * np.pi * resp.f[a_peak, l_peak]
        best = None
        for z0 in (0.01, 0.03, 0.1):
            sol = optimize.least_squares(lambda th: basis(th)[0], [np.log(w0), np.log(z0)],
                                         x_scale=[0.01, 0.3], xtol=1e-12, ftol=1e-12,
                                         gtol=1e-12)
            if best is None or sol.cost < best.cost:
                best = sol
        omega[i], zeta[i] = np.exp(best.x)
        gain[i] = basis(best.x)[1]
    return LinearStart(omega=omega, zeta=zeta, gain=gain)


def gains_and_coupling(gain: np.ndarray, params: StageParams) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``G0`` (3,) and the coupling ``C`` (3, 3) from a small-signal gain matrix.

    With the nominal allocation ``A_nom = Jinv diag(G0_nom) / d_p`` and the stage's
    ``A = Jinv diag(G0) / d_p``, volts map to pose at small signal by
    ``K = d_ss inv(Jinv) (I + C) Jinv diag(g) inv(Jinv)``, ``g = G0 / G0_nom`` and
    ``d_ss`` the small-signal stroke per volt of ``params``'s hysteresis
    (:func:`ztt_env.plant.small_signal_stroke_per_volt`). ``X = Jinv K Jinv / d_ss``
    equals ``(I + C) Jinv diag(g)``; the unit diagonal of ``I + C`` is three linear
    equations in ``1 / g``.

    Parameters
    ----------
    gain : numpy.ndarray, shape (3, 3)
        ``K`` [m/V, rad/V].
    params : StageParams
        Supplies ``Jinv``, the stroke and the hysteresis that sets ``d_ss``.

    Returns
    -------
    dc_gain : numpy.ndarray, shape (3,)
        ``G0`` [m or rad per effort unit].
    coupling : numpy.ndarray, shape (3, 3)
        ``C``, zero diagonal.
    """
    jinv = np.asarray(params.jinv)
    jinv_inv = np.linalg.inv(jinv)
    x = jinv @ gain @ jinv / small_signal_stroke_per_volt(params)
    m = x * jinv_inv.T  # m[i, k] = x[i, k] * jinv_inv[k, i]
    w = np.linalg.solve(m, np.ones(3))
    c = x @ np.diag(w) @ jinv_inv - np.eye(3)
    np.fill_diagonal(c, 0.0)
    return np.asarray(StageParams().dc_gain) / w, c
