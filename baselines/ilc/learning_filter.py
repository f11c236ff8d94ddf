"""The learning filter: the regularised inverse of the identified loop (docs/ilc.md, step 2)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import fft as sfft

from baselines.ilc.design import FFT_WORKERS, FULL_REACH, ILCDesign
from baselines.ilc.identification import ClosedLoopModel
from baselines.ilc.signals import band_mean, q_pad, q_response
from ztt_env.validation import check_number


def _channel_weights(design: ILCDesign) -> np.ndarray:
    """Cost of each input channel in the minimum-norm inverse, shape (n_in,)."""
    return np.concatenate([np.full(3, design.effort_weight if p == "effort" else 1.0)
                           for p in design.paths])


def _inverse(g: np.ndarray, cols: np.ndarray, design: ILCDesign) -> np.ndarray:
    """Regularised weighted minimum-norm right inverse of the model's columns ``cols``.

    ``g`` (nf, 3, n_in) is the scaled model; the result (nf, n_in, 3) is zero in
    the rows of the channels not in ``cols``.
    """
    gs = g[:, :, cols]
    if not design.mimo:
        gs = gs * (np.arange(3)[:, None] == cols[None, :] % 3)[None]
    w = _channel_weights(design)[cols]
    gw = gs / w[None, None, :]
    a = np.einsum("fik,fjk->fij", gw, np.conj(gs)) + design.regularization * np.eye(3)[None]
    # L = W⁻¹ Gᴴ A⁻¹, solved as Aᵀ Lᵀ = (W⁻¹ Gᴴ)ᵀ = conj(G) / w
    lt = np.linalg.solve(np.transpose(a, (0, 2, 1)), np.conj(gw))
    out = np.zeros((g.shape[0], g.shape[2], 3), dtype=complex)
    out[:, cols] = np.transpose(lt, (0, 2, 1))
    return out


def _path_sets(design: ILCDesign) -> list[np.ndarray]:
    """Channel sets the filter may use at a frequency: all paths first, then each alone."""
    n = len(design.paths)
    sets = [np.arange(3 * n)]
    if n > 1:
        sets += [np.arange(3 * k, 3 * k + 3) for k in range(n)]
    return sets


def _sigma_max(m: np.ndarray) -> np.ndarray:
    return np.linalg.norm(m, 2, axis=(1, 2))


@dataclass(frozen=True, eq=False)
class LearningFilter:
    """The learning operator of one reference, and its convergence bound.

    Built by :func:`learning_filter`. On the design grid (``freqs``) it holds
    the model and its inverse in scaled coordinates (every axis divided by
    :attr:`ILCDesign.scale`, the effort in pose-equivalent units); on the trial's
    own grid it holds the Q-filter and the per-axis weights used by
    :meth:`update`.

    Attributes
    ----------
    design : ILCDesign
    freqs : numpy.ndarray, shape (nf,)
        Design grid [Hz].
    response : numpy.ndarray of complex, shape (nf, 3, n_in)
        Mean identified model, scaled.
    inverse : numpy.ndarray of complex, shape (nf, n_in, 3)
        Learning filter ``L`` times the trust weight, scaled (without ``α``).
    trust : numpy.ndarray, shape (nf,)
        Model trust weight in [0, 1].
    uncertainty : numpy.ndarray, shape (nf,)
        Relative model error ``u(ω)`` the trust weight comes from.
    paths_used : numpy.ndarray of int, shape (nf,)
        Bit ``k`` set where path ``design.paths[k]`` is used: per frequency the
        filter inverts the set of paths with the largest product of trust and
        reach (the smallest singular value of ``G L``), all of them where they
        tie.
    prior : numpy.ndarray, shape (nf,)
        Weight of the identity prior (``ILCDesign.prior_band_hz``) per frequency.
    snr : numpy.ndarray, shape (nf, 3)
        Per-axis sensor-share weight in [0, 1], on the design grid.
    q : numpy.ndarray, shape (nf,)
        Q-filter response.
    bound : float
        ``sup_ω σ̄(Q (I − α G L W))`` on the mean model (``W`` the weights), over
        the frequencies the model carries (``prior == 0``; where the identity
        prior acts the model is not trusted, and only the trials can show the
        learning monotone).
    bound_crossval : float
        The same, worst over the repeats, for each repeat's model against the
        filter designed from the other repeats.
    rate : float
        ``sup σ̄(Q (I − α G L))`` without the sensor-share weights over the band
        where ``Q · trust >= 0.5`` and the prior does not act: the slowest
        contraction per trial of a
        repeating error the filter learns (``1 − α`` for an exact, trusted model
        with ``Q = 1``).
    """

    design: ILCDesign
    freqs: np.ndarray
    response: np.ndarray
    inverse: np.ndarray
    trust: np.ndarray
    uncertainty: np.ndarray
    paths_used: np.ndarray
    prior: np.ndarray
    snr: np.ndarray
    q: np.ndarray
    bound: float
    bound_crossval: float
    rate: float
    _l_trial: np.ndarray = field(repr=False)
    _m: int = field(repr=False)
    _q_trial: np.ndarray = field(repr=False)
    _snr_trial: np.ndarray = field(repr=False)
    _n: int = field(repr=False)

    def contraction(self) -> np.ndarray:
        """Return ``σ̄(Q (I − α G L W))`` per design frequency, shape (nf,)."""
        return _contraction(self.q, self.design.gain, self.response, self.inverse, self.snr)

    def update(self, x: np.ndarray, error: np.ndarray) -> np.ndarray:
        """Return the next trial's inputs ``Q (x + α L W e)``.

        Parameters
        ----------
        x : numpy.ndarray, shape (n_steps, n_in)
            This trial's inputs (SI: [m, rad] offsets, effort units).
        error : numpy.ndarray, shape (n_steps, 3)
            This trial's measured error ``r − y_meas`` [m, rad].

        Returns
        -------
        numpy.ndarray, shape (n_steps, n_in)
        """
        n, m, w = self._n, self._m, FFT_WORKERS
        ew = sfft.irfft(sfft.rfft(error, n=m, axis=0, workers=w) * self._snr_trial, n=m, axis=0,
                        workers=w)[:n]
        # L applied as the circular convolution on the trial grid (m >= n + the FIR's
        # length: equal to the linear convolution with the lag-centred FIR on [0, n))
        lw = np.einsum("fik,fk->fi", self._l_trial, sfft.rfft(ew, n=m, axis=0, workers=w))
        dx = sfft.irfft(lw, n=m, axis=0, workers=w)[:n]
        xq = (sfft.rfft(x + self.design.gain * dx, n=m, axis=0, workers=w)
              * self._q_trial[:, None])
        return sfft.irfft(xq, n=m, axis=0, workers=w)[:n]


def _contraction(q: np.ndarray, gain: float, g: np.ndarray, inv: np.ndarray,
                 w: np.ndarray) -> np.ndarray:
    gl = np.einsum("fik,fkj->fij", g, inv) * w[:, None, :]
    return q * _sigma_max(np.eye(3)[None] - gain * gl)


def _design_grid(nlag: int) -> int:
    return sfft.next_fast_len(max(16384, 8 * nlag), real=True)


def _sensor_weights(model: ClosedLoopModel, design: ILCDesign, m: int,
                    ft: np.ndarray) -> np.ndarray:
    """Per trial-grid bin and axis, the share of the base's error that repeats, (len(ft), 3).

    The repeats' unperturbed runs give the mean (repeating) spectrum and the
    spread about it (the sensor's part); ones if ``design.snr_weight`` is off.
    """
    if not design.snr_weight:
        return np.ones((len(ft), 3))
    rep = model.fir.shape[0]
    spec = sfft.rfft(model.base_errors, n=m, axis=1)
    mean = spec.mean(axis=0)
    noise = np.sum(np.abs(spec - mean[None]) ** 2, axis=0) / (rep - 1)
    del spec
    pm = band_mean(np.abs(mean) ** 2, ft, design.band_ratio)
    pn = band_mean(noise, ft, design.band_ratio)
    det = np.maximum(pm - pn / rep, 0.0)
    den = det + design.snr_margin * pn
    return np.divide(det, den, out=np.zeros_like(det), where=den > 0)


def _trial_filter(l_si: np.ndarray, md: int, m: int) -> np.ndarray:
    """Return the SI learning filter ``l_si`` (design grid of ``md``) on the trial grid of ``m``.

    The filter is a lag-centred FIR of ``md`` taps; lag ``k - md // 2`` goes to
    index ``(k - md // 2) mod m`` of the trial grid.
    """
    fir = np.fft.fftshift(sfft.irfft(l_si, n=md, axis=0), axes=0)
    lag0 = md // 2
    h = np.zeros((m,) + fir.shape[1:])
    h[:md - lag0] = fir[lag0:]
    h[m - lag0:] = fir[:lag0]
    return sfft.rfft(h, axis=0)


def learning_filter(model: ClosedLoopModel, design: ILCDesign | None = None) -> LearningFilter:
    """Design the learning filter from an identified model (see the module docstring).

    Parameters
    ----------
    model : ClosedLoopModel
        From :func:`identify_closed_loop` with the same paths.
    design : ILCDesign, optional
        Default ``ILCDesign()``.

    Returns
    -------
    LearningFilter
    """
    design = ILCDesign() if design is None else design
    if tuple(model.paths) != design.paths:
        raise ValueError(f"the model has paths {model.paths}, the design {design.paths}")
    dt, n = model.dt, model.n_steps
    fs = 1.0 / dt
    check_number("q_bandwidth_hz", design.q_bandwidth_hz, 0.0, fs / 2.0, lo_open=True,
                 hi_open=True, unit="Hz")
    rep, nlag, _, ni = model.fir.shape
    d = np.asarray(design.scale)
    din = np.tile(d, ni // 3)
    md = _design_grid(nlag)
    freqs = sfft.rfftfreq(md, dt)
    gr = model.frequency_response(md) * din[None, None, None, :] / d[None, None, :, None]
    g = gr.mean(axis=0)
    # per path set: the inverse, its trust and its reach (the smallest singular value
    # of G L, 0 where the set cannot move some axis); per frequency the set with the
    # largest trust x reach (all paths where they tie): a path whose model the repeats
    # disagree on is dropped, a path that cannot act is not chosen for its trust
    sets = _path_sets(design)
    invs = [_inverse(g, cols, design) for cols in sets]
    if design.trust_sigma > 0.0:
        se = np.sqrt(np.sum(np.abs(gr - g[None]) ** 2, axis=0) / (rep * (rep - 1)))
        uncs = np.stack([band_mean((design.trust_sigma * _sigma_max(se[:, :, cols])
                                     * _sigma_max(inv))[:, None], freqs, design.band_ratio)[:, 0]
                         for cols, inv in zip(sets, invs, strict=True)])
        trusts = np.clip((1.0 - uncs) / (1.0 - design.trust_full), 0.0, 1.0)
    else:
        uncs = np.zeros((len(sets), len(freqs)))
        trusts = np.ones((len(sets), len(freqs)))
    reach = np.stack([np.linalg.svd(np.einsum("fik,fkj->fij", g, inv), compute_uv=False)[:, -1]
                      for inv in invs])
    pick = np.argmax(trusts * reach, axis=0)
    rows = np.arange(len(freqs))
    trust, unc = trusts[pick, rows], uncs[pick, rows]
    # below prior_band_hz, where the model is not trusted or the chosen set cannot act,
    # the identity on the reference path takes its place (an integrating loop's T -> I
    # as ω -> 0), in proportion to what the model does not cover
    prior = np.zeros((len(freqs), ni, 3))
    if design.prior_band_hz > 0.0 and "reference" in design.paths:
        k = 3 * design.paths.index("reference")
        cover = trust * np.clip(reach[pick, rows] / FULL_REACH, 0.0, 1.0)
        wp = (1.0 - cover) * (freqs < design.prior_band_hz)
        for ax in range(3):
            prior[:, k + ax, ax] = wp

    def assemble(inverses: list[np.ndarray]) -> np.ndarray:
        return np.stack(inverses)[pick, rows] * trust[:, None, None] + prior

    linv = assemble(invs)
    used = np.zeros(len(freqs), dtype=np.int64)
    for k, cols in enumerate(sets):
        used[pick == k] = sum(1 << int(c // 3) for c in cols[::3])
    # the trial grid: Q and the per-axis sensor-share weights
    pad = max(md // 2, q_pad(dt, design.q_bandwidth_hz), n // 8)
    m = sfft.next_fast_len(n + 2 * pad, real=True)
    ft = sfft.rfftfreq(m, dt)
    q_trial = q_response(ft, dt, design.q_bandwidth_hz, design.q_order)
    snr_trial = _sensor_weights(model, design, m, ft)
    snr = np.stack([np.interp(freqs, ft, snr_trial[:, k]) for k in range(3)], axis=1)
    q = q_response(freqs, dt, design.q_bandwidth_hz, design.q_order)
    # the bounds certify the bins the model carries; where the identity prior acts the
    # model is not trusted by definition, and the trials' monotonicity is the check
    wprior = prior.max(axis=(1, 2))
    cert = wprior == 0.0
    bound = float(_contraction(q[cert], design.gain, g[cert], linv[cert], snr[cert]).max())
    worst = 0.0
    for r in range(rep):
        g_loo = (rep * g - gr[r]) / (rep - 1)
        l_loo = assemble([_inverse(g_loo, cols, design) for cols in sets])
        worst = max(worst, float(_contraction(q[cert], design.gain, gr[r][cert], l_loo[cert],
                                              snr[cert]).max()))
    band = (q * trust >= 0.5) & cert
    rate = (float(_contraction(q[band], design.gain, g[band], linv[band],
                               np.ones((int(band.sum()), 3))).max()) if band.any() else 1.0)
    l_trial = _trial_filter(linv * (model.input_scale * din)[None, :, None] / d[None, None, :],
                            md, m)
    return LearningFilter(design, freqs, g, linv, trust, unc, used, wprior, snr, q, bound, worst,
                          rate,
                          _l_trial=l_trial, _m=m, _q_trial=q_trial,
                          _snr_trial=snr_trial, _n=n)

