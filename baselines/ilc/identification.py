"""Identification of the base's closed loop on the reference (docs/ilc.md, step 1)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft
from scipy.linalg import LinAlgError, cho_factor, cho_solve, solve_toeplitz, toeplitz

from baselines.ilc.design import IDENTIFICATION_SEED_BASE, ILCDesign
from baselines.ilc.runs import run_batch
from baselines.ilc.signals import check_seeds, excitation, xcorr
from ztt_env import StageParams
from ztt_env.loop.controller import Controller
from ztt_env.references import Reference


@dataclass(frozen=True, eq=False)
class ClosedLoopModel:
    """Identified response of a closed loop to the ILC's inputs, around one reference.

    Attributes
    ----------
    fir : numpy.ndarray, shape (repeats, n_lags, 3, n_in)
        Per repeat, the FIR from each input channel (in pose-equivalent units:
        a reference offset [m, rad], or the effort whose static pose is 1 m or
        1 rad) to the measured pose [m, rad]; lag ``k - lag0`` at index ``k``.
    lag0 : int
        Index of lag 0 (the number of non-causal lags).
    paths : tuple of str
        Input paths, see :class:`ILCDesign`.
    input_scale : numpy.ndarray, shape (n_in,)
        SI input per pose-equivalent unit: 1 for a reference offset,
        ``1 / dc_gain`` [effort units per m or rad] for an effort.
    base_errors : numpy.ndarray, shape (repeats, n_steps, 3)
        Measured-pose error ``r − y_meas`` of each repeat's unperturbed run [m, rad].
    dt : float
        Sample period [s].
    seeds : tuple of int
        Noise seeds of the runs, in the order they were used.
    """

    fir: np.ndarray
    lag0: int
    paths: tuple[str, ...]
    input_scale: np.ndarray
    base_errors: np.ndarray
    dt: float
    seeds: tuple[int, ...]

    @property
    def n_steps(self) -> int:
        """Trial length [samples]."""
        return int(self.base_errors.shape[1])

    def frequency_response(self, m: int) -> np.ndarray:
        """Return each repeat's response on the ``rfft`` grid of ``m`` samples.

        Returns
        -------
        numpy.ndarray of complex, shape (repeats, m // 2 + 1, 3, n_in)
            At ``scipy.fft.rfftfreq(m, dt)`` [Hz].
        """
        r, k, _, ni = self.fir.shape
        if m < k:
            raise ValueError(f"grid of {m} samples is shorter than the FIR ({k} lags)")
        h = np.zeros((r, m, 3, ni))
        h[:, :k - self.lag0] = self.fir[:, self.lag0:]
        if self.lag0:
            h[:, m - self.lag0:] = self.fir[:, :self.lag0]
        return sfft.rfft(h, axis=1)


def identification_runs(design: ILCDesign) -> int:
    """Return the number of closed-loop runs (and noise seeds) of :func:`identify_closed_loop`."""
    per = 2 if design.paired else 1
    return design.identification_repeats * (1 + per * design.n_inputs)


class _Normal:
    """The Toeplitz normal equations of one excitation ``p``: autocorrelation ``ac``.

    A few right-hand sides (up to 2 plants) are solved by Levinson's recursion
    (:func:`scipy.linalg.solve_toeplitz`, about 6 ms each at 2081 lags); more by one
    Cholesky factor (about 60 ms and 35 MB), kept for the next group when ``keep``. Both
    solve the same system, so they agree to round-off. A matrix that is not numerically
    positive definite (``fir_ridge = 0``) falls back on Levinson.
    """

    #: Right-hand sides from which one Cholesky factor is cheaper than Levinson per column.
    CHOLESKY_FROM = 10

    def __init__(self, p: np.ndarray, ac: np.ndarray, keep: bool) -> None:
        self.p, self.ac, self.keep = p, ac, keep
        self._factor: tuple[np.ndarray, bool] | None = None

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Return ``T⁻¹ rhs``, ``T`` the symmetric Toeplitz matrix of ``ac``; rhs (n_lags, k)."""
        factor = self._factor
        if factor is None and rhs.shape[1] >= self.CHOLESKY_FROM:
            try:
                factor = cho_factor(toeplitz(self.ac), overwrite_a=True)
            except LinAlgError:
                factor = None
        if factor is None:
            return solve_toeplitz(self.ac, rhs)
        if self.keep:
            self._factor = factor
        return cho_solve(factor, rhs)


#: Samples x axes x runs of the measured errors one batch of :func:`identify_closed_loops`
#: keeps (about 270 MB): plants are identified in groups that fit.
_BATCH_VALUES = 1 << 25


def identify_closed_loop(reference: Reference, controller: Controller,
                         params: StageParams | None = None, *,
                         design: ILCDesign | None = None,
                         seeds: Sequence[int] | None = None) -> ClosedLoopModel:
    """Identify the closed loop's response to the ILC's inputs around ``reference``.

    Per repeat: one unperturbed run, then per input channel two runs with
    independent excitations ``p_a``, ``p_b`` (:attr:`ILCDesign.excitation_rms`,
    band-limited to :attr:`ILCDesign.excitation_band_hz`); the FIR is the least-squares
    fit of ``y_a − y_b`` on ``p_a − p_b`` (unpaired, :attr:`ILCDesign.paired` off: one
    run per channel, the fit of ``y − y_0`` on ``p``, ``y_0`` the repeats' mean
    unperturbed output) (Toeplitz normal equations, ridge
    :attr:`ILCDesign.fir_ridge`), constrained to the static gain of a loop with
    integral action when :attr:`ILCDesign.integral_action` is set.

    Parameters
    ----------
    reference : Reference
        The reference the ILC will learn.
    controller : Controller
        The base.
    params : StageParams, optional
        Plant (default ``StageParams()``).
    design : ILCDesign, optional
        Default ``ILCDesign()``.
    seeds : sequence of int, optional
        Noise seeds, :func:`identification_runs` of them, none in
        :data:`TEST_SEEDS`; default ``IDENTIFICATION_SEED_BASE + k``.

    Returns
    -------
    ClosedLoopModel
    """
    return identify_closed_loops(reference, controller,
                                 [StageParams() if params is None else params],
                                 design=design, seeds=seeds)[0]


def identify_closed_loops(reference: Reference, controller: Controller,
                          plants: Sequence[StageParams], *, design: ILCDesign | None = None,
                          seeds: Sequence[int] | None = None) -> list[ClosedLoopModel]:
    """Run :func:`identify_closed_loop` on each of ``plants``, in compiled batches.

    Every plant gets the same excitations and noise seeds, so the Toeplitz normal
    equations of a channel are the same for all plants: from 3 plants on, they are
    factored once (Cholesky; the autocorrelation of the excitation is positive definite
    with the ridge) instead of solved per plant by Levinson's recursion, which agrees to
    round-off. Plants are run in groups whose recorded errors fit in about 270 MB.

    Returns
    -------
    list of ClosedLoopModel
        One per plant, in order.
    """
    design = ILCDesign() if design is None else design
    plants = list(plants)
    n_runs = identification_runs(design)
    seeds = check_seeds("seeds", range(IDENTIFICATION_SEED_BASE,
                                        IDENTIFICATION_SEED_BASE + n_runs)
                         if seeds is None else seeds, n_runs)
    n, dt = reference.n_steps, reference.dt
    ni = design.n_inputs
    rep = design.identification_repeats
    k1, k2 = design.fir_noncausal, design.fir_length
    nlag = k1 + k2 + 1
    if n < 2 * nlag:
        raise ValueError(f"the reference has {n} samples; identifying a {nlag}-lag FIR needs "
                         f"at least {2 * nlag} (shorten ILCDesign.fir_length)")
    per = 2 if design.paired else 1
    chan = np.repeat(np.arange(ni), per)
    amp = np.tile(np.asarray(design.excitation_rms), len(design.paths))
    group = max(1, _BATCH_VALUES // (per * ni * n * 3))
    # the excitations and their normal equations: the same for every plant
    excs, factors = [], []
    for r in range(rep):
        sd = seeds[rep + r * per * ni:rep + (r + 1) * per * ni]
        exc = np.stack([excitation(n, dt, design.excitation_band_hz, s) * amp[c]
                        for s, c in zip(sd, chan, strict=True)])
        excs.append(exc)
        for i in range(ni):
            p = exc[2 * i] - exc[2 * i + 1] if design.paired else exc[i]
            ac = xcorr(p, p[:, None], 0, nlag - 1)[:, 0]
            ac[0] *= 1.0 + design.fir_ridge
            factors.append(_Normal(p, ac, keep=len(plants) > group))
    out: list[ClosedLoopModel] = []
    for g in range(0, len(plants), group):
        out += _identify_group(reference, controller, plants[g:g + group], design, seeds,
                               excs, factors)
    return out


def _identify_group(reference: Reference, controller: Controller, plants: list[StageParams],
                    design: ILCDesign, seeds: Sequence[int], excs: list[np.ndarray],
                    factors: list[_Normal]) -> list[ClosedLoopModel]:
    """Identify ``plants`` in one batch per repeat (see :func:`identify_closed_loops`)."""
    n_p, ni, rep = len(plants), design.n_inputs, design.identification_repeats
    k1, nlag = design.fir_noncausal, design.fir_noncausal + design.fir_length + 1
    per = 2 if design.paired else 1
    chan = np.repeat(np.arange(ni), per)
    scale_in = np.stack([np.concatenate([np.ones(3) if p == "reference"
                                         else 1.0 / np.asarray(q.dc_gain, dtype=float)
                                         for p in design.paths]) for q in plants])
    # one batch of the unperturbed runs, then one batch per repeat of its excited runs
    # (plant by plant, channel by channel: p_a, then p_b when paired), seeds in that order
    base = run_batch(reference, controller, [q for q in plants for _ in range(rep)],
                     list(seeds[:rep]) * n_p, None, design.paths, errors=True).error
    if base is None:
        raise RuntimeError("the batch returned no errors")
    base_errors = base.reshape(n_p, rep, *base.shape[1:])
    e0 = base_errors.mean(axis=1)
    fir = np.zeros((n_p, rep, nlag, 3, ni))
    runs = np.repeat(np.arange(n_p), len(chan))
    ch = np.tile(chan, n_p)
    for r in range(rep):
        sd = seeds[rep + r * per * ni:rep + (r + 1) * per * ni]
        exc = excs[r]

        def get(lo: int, hi: int, exc: np.ndarray = exc, ch: np.ndarray = ch) -> np.ndarray:
            x = np.zeros((len(ch), hi - lo, ni))
            k = np.arange(len(ch))
            x[k, :, ch] = exc[k % len(chan), lo:hi] * scale_in[runs, ch][:, None]
            return x

        err = run_batch(reference, controller, [plants[j] for j in runs], list(sd) * n_p,
                        get, design.paths, errors=True).error
        if err is None:
            raise RuntimeError("the batch returned no errors")
        err = err.reshape(n_p, len(chan), *err.shape[1:])
        for i in range(ni):
            eq = factors[r * ni + i]
            if design.paired:  # y_a - y_b = (r - y_b) - (r - y_a)
                dy = err[:, 2 * i + 1] - err[:, 2 * i]
            else:
                dy = e0 - err[:, i]
            sol = eq.solve(np.column_stack([xcorr(eq.p, dy[j], k1, design.fir_length)
                                            for j in range(n_p)] + [np.ones(nlag)]))
            one = sol[:, -1]
            target = (np.eye(3)[:, i % 3] if design.paths[i // 3] == "reference"
                      else np.zeros(3))
            for j in range(n_p):
                h = sol[:, 3 * j:3 * j + 3]
                if design.integral_action:  # Σ h = target: least squares under that constraint
                    h = h + np.outer(one, (target - h.sum(axis=0)) / one.sum())
                fir[j, r, :, :, i] = h
        del err
    return [ClosedLoopModel(fir[j], k1, design.paths, scale_in[j], base_errors[j],
                            reference.dt, tuple(seeds)) for j in range(n_p)]
