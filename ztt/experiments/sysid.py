"""System identification: the paper's 1–250 Hz chirp, one actuator at a time.

Each actuator in turn gets a linear voltage chirp about the bias, open loop,
through the same compiled loop as the closed-loop tests and the full plant
chain (hysteresis, coupling, noise, 16-bit quantisation). From the three
runs the 3×3 frequency response from actuator voltage to *measured* pose is
estimated with :func:`scipy.signal.csd` / :func:`scipy.signal.welch` over
one boxcar window spanning the whole record, which is padded with rest so
that the response has died out at both ends (for a deterministic tapered
chirp this is the exact ratio of the spectra). It is mapped to the
Cartesian effort input of the paper's transfer functions with the plant's
allocation ``v = v_bias + A u`` (:func:`ztt_env.plant.allocation_matrix`),
divided by the zero-order-hold factor ``exp(-jωT/2) sinc(ωT/2)`` of the
10 kHz sampling (known, not fitted), and a second-order
``b0 / (s² + a1 s + a0)`` is fitted to each diagonal entry over 1–250 Hz
(Levy's linear least squares, refined by relative complex nonlinear least
squares).

The paper's TFs are the stage's nominal, large-signal model (docs/model.md
§2.3). With hysteresis on, the small-signal gain of the Bouc–Wen element is
``(1 - α) / ρ`` = 0.817 (the model's α and full-cycle ρ), so the identified
numerators come out at that fraction of the paper's while the denominators
(resonance and damping) match; :attr:`SysidResult.expected_gain_ratio`
carries the prediction and the numerators are judged against the paper's
times it. Beside them, :func:`large_signal_gain` measures the slope of a slow
full-range cycle per axis, the gain the paper's TFs describe.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from ztt.experiments.closed_loop_tests import run_efforts
from ztt_env import StageParams
from ztt_env.metrics import DISPLAY_SCALE
from ztt_env.paper import AXES, paper_results
from ztt_env.plant import FLAG_PROBE, allocation_matrix, small_signal_stroke_per_volt
from ztt_env.references import chirp_signal

__all__ = ["SysidResult", "run_sysid", "fit_second_order", "large_signal_gain", "SWEEP_S",
           "SWEEP_RANGE_S", "QUICK_SWEEP_S"]

#: Chirp per actuator of an identification [s].
SWEEP_S = 10.0
#: Allowed length of one actuator's sweep [s] (each is tapered over 0.2 s at both ends).
SWEEP_RANGE_S: tuple[float, float] = (1.0, 600.0)
#: Chirp per actuator of a quick ``ztt bench`` [s] (a smoke run).
QUICK_SWEEP_S = 2.0


def fit_second_order(f: np.ndarray, h: np.ndarray) -> tuple[float, float, float]:
    """Fit ``b0 / (s² + a1 s + a0)`` to a frequency response.

    Parameters
    ----------
    f : numpy.ndarray, shape (n,)
        Frequencies [Hz], > 0.
    h : numpy.ndarray of complex, shape (n,)
        Response at ``f`` (µm or µrad per effort unit, as the paper's TFs).

    Returns
    -------
    (b0, a1, a0) : tuple of float
        Numerator [unit/s²] and denominator coefficients [1/s, 1/s²].
    """
    s = 2j * np.pi * np.asarray(f, dtype=float)
    h = np.asarray(h, dtype=complex)
    # Levy: h (s² + a1 s + a0) = b0, linear in (a1, a0, b0); weighted by 1/|h|
    m = np.column_stack([h * s, h, -np.ones_like(h)])
    rhs = -h * s * s
    w = 1.0 / np.abs(np.concatenate([h, h]))
    lin, *_ = np.linalg.lstsq(np.vstack([m.real, m.imag]) * w[:, None],
                              np.concatenate([rhs.real, rhs.imag]) * w, rcond=None)

    def resid(th: np.ndarray) -> np.ndarray:
        e = (th[2] / (s * s + th[0] * s + th[1]) - h) / np.abs(h)
        return np.concatenate([e.real, e.imag])

    sol = optimize.least_squares(resid, lin, x_scale=np.abs(lin) + 1e-12).x
    a1, a0, b0 = (float(x) for x in sol)
    return b0, a1, a0


@dataclass
class SysidResult:
    """Identified frequency responses and second-order fits.

    Attributes
    ----------
    f : numpy.ndarray, shape (n_f,)
        Frequencies of the fitted band [Hz].
    frf : numpy.ndarray of complex, shape (3, 3, n_f)
        Cartesian FRF ``[axis, effort axis, f]`` from effort to measured pose,
        hold factor removed [µm or µrad per effort unit].
    tf : dict
        Per axis ``{"num": [b0], "den": [1, a1, a0]}`` (the paper's layout).
    resonance_hz : numpy.ndarray, shape (3,)
        Undamped natural frequency of each fit, ``sqrt(a0) / 2π`` [Hz].
    peak_hz : numpy.ndarray, shape (3,)
        Frequency of the largest FRF magnitude per axis [Hz] (resolution
        ``1 / record length``).
    cross_coupling : numpy.ndarray, shape (3, 3)
        Peak |off-diagonal FRF| relative to the peak of its row's diagonal [-].
    amplitude_v : float
        Chirp amplitude per actuator [V].
    probe_out_count : int
        Samples with a probe out of range (should be 0).
    expected_gain_ratio : float
        The model's small-signal gain relative to the TFs, ``(1 - α) / ρ``
        with hysteresis on (1 without): the numerator ratio a small-signal
        chirp should find [-].
    large_signal_ratio : numpy.ndarray, shape (3,)
        Slope of a slow full-range cycle per axis over the paper's DC gain
        ``num / den[2]`` (:func:`large_signal_gain`) [-]; NaN if not measured.
    """

    f: np.ndarray
    frf: np.ndarray
    tf: dict
    resonance_hz: np.ndarray
    peak_hz: np.ndarray
    cross_coupling: np.ndarray
    amplitude_v: float
    probe_out_count: int
    expected_gain_ratio: float = 1.0
    large_signal_ratio: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))

    def fit_response(self, axis: int) -> np.ndarray:
        """Return the fitted TF of ``axis`` evaluated on :attr:`f` (complex, (n_f,))."""
        name = AXES[axis]
        b0 = self.tf[name]["num"][0]
        _, a1, a0 = self.tf[name]["den"]
        s = 2j * np.pi * self.f
        return b0 / (s * s + a1 * s + a0)

    def to_dict(self) -> dict:
        """Return the JSON block of ``benchmark.json["sysid"]`` (paper values beside)."""
        paper = paper_results()["system_identification"]
        tf_err = {}
        for ax in AXES:
            sim = [self.tf[ax]["num"][0], *self.tf[ax]["den"][1:]]
            pap = [paper["transfer_functions"][ax]["num"][0],
                   *paper["transfer_functions"][ax]["den"][1:]]
            tf_err[ax] = {k: 100.0 * (a / b - 1.0) for k, a, b in zip(("b0", "a1", "a0"),
                                                                     sim, pap, strict=True)}
        return {
            "resonance_hz": {ax: {"sim": float(self.resonance_hz[i]),
                                  "paper": paper["resonance_hz"][ax],
                                  "peak_sim": float(self.peak_hz[i])}
                             for i, ax in enumerate(AXES)},
            "tf": {ax: {"sim": self.tf[ax], "paper": paper["transfer_functions"][ax],
                        "error_pct": tf_err[ax]} for ax in AXES},
            "cross_coupling_peak_ratio": {ax: {AXES[j]: float(self.cross_coupling[i, j])
                                               for j in range(3) if j != i}
                                          for i, ax in enumerate(AXES)},
            "numerator_ratio": {ax: self.tf[ax]["num"][0]
                                / paper["transfer_functions"][ax]["num"][0] for ax in AXES},
            "expected_small_signal_gain_ratio": self.expected_gain_ratio,
            "numerator_vs_predicted_pct": {
                ax: 100.0 * (self.tf[ax]["num"][0] / (paper["transfer_functions"][ax]["num"][0]
                                                      * self.expected_gain_ratio) - 1.0)
                for ax in AXES},
            "large_signal_gain_ratio": {ax: (None if not np.isfinite(x) else float(x))
                                        for ax, x in zip(AXES, self.large_signal_ratio,
                                                         strict=True)},
            "amplitude_V": self.amplitude_v,
            "probe_out_count": self.probe_out_count,
            "units": {"num": "unit/s^2 (um or urad per effort unit)", "den": "[1, 1/s, 1/s^2]"},
        }


def run_sysid(params: StageParams | None = None, seed: int = 0, *, sweep_s: float = SWEEP_S,
              amplitude_v: float = 0.5, f0: float = 1.0, f1: float = 250.0,
              n_large: int = 20000) -> SysidResult:
    """Run the chirp identification and fit a second-order TF per axis.

    Parameters
    ----------
    params : StageParams, optional
        The plant to identify (default ``StageParams()``, the full chain).
    seed : int
        Noise seed of the first run (the others use ``seed + 1``, ``seed + 2``).
    sweep_s : float
        Duration of each actuator's sweep [s], in [1, 600].
    amplitude_v : float
        Chirp amplitude on the actuator [V], > 0 and small enough that the
        resonant response keeps every probe in range (0.5 V: about ±10 µm of
        gap at the Z resonance).
    f0, f1 : float
        Sweep band [Hz]; the fit uses the same band.
    n_large : int
        Samples per sweep of the large-signal cycle (:func:`large_signal_gain`).

    Returns
    -------
    SysidResult

    Raises
    ------
    ValueError
        On a non-positive amplitude or duration, or an empty band.
    """
    p = StageParams() if params is None else params
    if not (np.isfinite(sweep_s) and SWEEP_RANGE_S[0] <= sweep_s <= SWEEP_RANGE_S[1]):
        raise ValueError(f"sweep_s={sweep_s!r} must be in [1, 600] s (each sweep is tapered "
                         "over 0.2 s at both ends)")
    if not (amplitude_v > 0 and np.isfinite(amplitude_v)):
        raise ValueError(f"amplitude_v={amplitude_v!r} must be a finite number > 0 [V]")
    if not (0 < f0 < f1 < 0.5 / p.dt):
        raise ValueError(f"band f0={f0!r}, f1={f1!r} must satisfy 0 < f0 < f1 < Nyquist "
                         f"{0.5 / p.dt:g} Hz")
    dt = p.dt
    c = chirp_signal(sweep_s, f0, f1, dt)
    k = int(round(0.2 / dt))
    taper = 0.5 - 0.5 * np.cos(np.pi * np.arange(k) / k)
    c[:k] *= taper
    c[-k:] *= taper[::-1]
    c = np.concatenate([np.zeros(int(round(0.5 / dt))), c, np.zeros(int(round(1.0 / dt)))])
    n = c.size
    a = allocation_matrix(p)
    efforts = np.zeros((3, n, 3))
    for i in range(3):
        dv = np.zeros((n, 3))
        dv[:, i] = amplitude_v * c
        efforts[i] = np.linalg.solve(a, dv.T).T
    from scipy import signal  # about 1 s to import (it loads scipy.stats): only here

    kw = {"fs": 1.0 / dt, "nperseg": n, "window": "boxcar", "detrend": False}
    h_qv = np.zeros((3, 3, n // 2 + 1), dtype=complex)  # [actuator, axis, f]
    freq = np.zeros(0)
    probe_out = 0
    for i in range(3):
        res = run_efforts(efforts[i], p, seed + i)
        probe_out += int(np.count_nonzero(res.flags & FLAG_PROBE))
        x = res.volts[:, i] - p.v_bias
        freq, pxx = signal.welch(x, **kw)
        for j in range(3):
            _, pxy = signal.csd(x, res.q_meas[:, j], **kw)
            h_qv[i, j] = pxy / pxx
    band = (freq >= f0) & (freq <= f1)
    f = freq[band]
    wt = 2.0 * np.pi * f * dt
    hold = np.exp(-0.5j * wt) * np.sinc(wt / (2.0 * np.pi))
    frf = np.einsum("ijf,il->jlf", h_qv[:, :, band], a) / hold * DISPLAY_SCALE  # µm|µrad / unit
    tf, res_hz, peak = {}, np.zeros(3), np.zeros(3)
    cc = np.zeros((3, 3))
    for j, ax in enumerate(AXES):
        b0, a1, a0 = fit_second_order(f, frf[j, j])
        tf[ax] = {"num": [b0], "den": [1.0, a1, a0]}
        res_hz[j] = np.sqrt(a0) / (2.0 * np.pi)
        mag = np.abs(frf[j, j])
        peak[j] = f[int(np.argmax(mag))]
        cc[j] = np.abs(frf[j]).max(axis=1) / mag.max()
        cc[j, j] = 1.0
    return SysidResult(f=f, frf=frf, tf=tf, resonance_hz=res_hz, peak_hz=peak,
                       cross_coupling=cc, amplitude_v=float(amplitude_v),
                       probe_out_count=probe_out,
                       expected_gain_ratio=small_signal_stroke_per_volt(p) / p.stroke_per_volt,
                       large_signal_ratio=large_signal_gain(p, n_sweep=n_large))


def large_signal_gain(params: StageParams | None = None, n_sweep: int = 20000) -> np.ndarray:
    """Measure each axis's large-signal gain over the paper's, from a slow full-range cycle.

    For axis ``j`` the effort ``u_j`` (the other two at 0) goes from 0 to
    ``+U``, down to ``-U`` and back to ``+U`` in linear sweeps of ``n_sweep``
    samples each (2 s at 10 kHz: quasi-static against the 113–184 Hz
    modes), with ``U`` chosen so that the actuator with the largest
    allocation entry swings over the full 0–100 V. The gain is the slope of
    the last full cycle, ``(max q_j − min q_j) / 2U``, of the *true* pose
    (noise, quantisation and probe clipping off: the motion is far beyond
    the probes' range), divided by the paper's DC gain ``num / den[2]``.

    Parameters
    ----------
    params : StageParams, optional
        Plant (default ``StageParams()``, hysteresis and coupling as given).
    n_sweep : int
        Samples per sweep (>= 100).

    Returns
    -------
    numpy.ndarray, shape (3,)
        Large-signal gain / paper gain per axis [-] (1 for a plant whose
        full-cycle stroke is that of the TFs).

    Raises
    ------
    ValueError
        If ``n_sweep < 100``.
    """
    if int(n_sweep) < 100:
        raise ValueError(f"n_sweep={n_sweep!r} must be >= 100 samples")
    base = StageParams() if params is None else params
    p = base.replace(sensor_noise=False, quantization=False, probe_clip=False)
    n = int(n_sweep)
    a = allocation_matrix(p)
    shape = np.concatenate([np.linspace(0.0, 1.0, n // 2), np.linspace(1.0, -1.0, n),
                            np.linspace(-1.0, 1.0, n)])
    last = slice(shape.size - 2 * n, shape.size)
    tfs = paper_results()["system_identification"]["transfer_functions"]
    out = np.zeros(3)
    for j, ax in enumerate(AXES):
        u_max = 0.5 * (p.v_max - p.v_min) / float(np.max(np.abs(a[:, j])))
        efforts = np.zeros((shape.size, 3))
        efforts[:, j] = u_max * shape
        q = run_efforts(efforts, p, seed=0).q_true[last, j]
        g0 = tfs[ax]["num"][0] / tfs[ax]["den"][2] * 1e-6  # SI per effort unit
        out[j] = (q.max() - q.min()) / (2.0 * u_max) / g0
    return out
