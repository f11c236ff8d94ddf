"""Identification of the base's closed loop on the reference (docs/ilc.md, step 1)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft
from scipy.linalg import solve_toeplitz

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


def identify_closed_loop(reference: Reference, controller: Controller,
                         params: StageParams | None = None, *,
                         design: ILCDesign | None = None,
                         seeds: Sequence[int] | None = None) -> ClosedLoopModel:
    """Identify the closed loop's response to the ILC's inputs around ``reference``.

    Per repeat: one unperturbed run, then per input channel two runs with
    independent excitations ``p_a``, ``p_b`` (:attr:`ILCDesign.excitation_rms`,
    band-limited to :attr:`ILCDesign.excitation_band_hz`); the FIR is the least-squares
    fit of ``y_a − y_b`` on ``p_a − p_b`` (Toeplitz normal equations, ridge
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
    design = ILCDesign() if design is None else design
    params = StageParams() if params is None else params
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
    g0 = np.asarray(params.dc_gain, dtype=float)
    scale_in = np.concatenate([np.ones(3) if p == "reference" else 1.0 / g0
                               for p in design.paths])
    amp = np.tile(np.asarray(design.excitation_rms), len(design.paths))
    # one batch of the unperturbed runs, then one batch per repeat of its excited runs
    # (channel by channel: p_a, then p_b when paired), seeds in that order
    base_errors = run_batch(reference, controller, [params] * rep, seeds[:rep], None,
                             design.paths, errors=True).error
    if base_errors is None:
        raise RuntimeError("the batch returned no errors")
    e0 = base_errors.mean(axis=0)
    per = 2 if design.paired else 1
    fir = np.zeros((rep, nlag, 3, ni))
    for r in range(rep):
        sd = seeds[rep + r * per * ni:rep + (r + 1) * per * ni]
        chan = np.repeat(np.arange(ni), per)
        exc = np.stack([excitation(n, dt, design.excitation_band_hz, s) * amp[c]
                        for s, c in zip(sd, chan, strict=True)])

        def get(lo: int, hi: int, exc: np.ndarray = exc, chan: np.ndarray = chan) -> np.ndarray:
            x = np.zeros((len(chan), hi - lo, ni))
            x[np.arange(len(chan)), :, chan] = exc[:, lo:hi] * scale_in[chan][:, None]
            return x

        err = run_batch(reference, controller, [params] * len(sd), sd, get, design.paths,
                         errors=True).error
        if err is None:
            raise RuntimeError("the batch returned no errors")
        for i in range(ni):
            if design.paired:  # y_a - y_b = (r - y_b) - (r - y_a)
                dy, p = err[2 * i + 1] - err[2 * i], exc[2 * i] - exc[2 * i + 1]
            else:
                dy, p = e0 - err[i], exc[i]
            ac = xcorr(p, p[:, None], 0, nlag - 1)[:, 0]
            ac[0] *= 1.0 + design.fir_ridge
            sol = solve_toeplitz(ac, np.column_stack([xcorr(p, dy, k1, k2), np.ones(nlag)]))
            h, one = sol[:, :3], sol[:, 3]
            if design.integral_action:  # Σ h = target: the least-squares fit under that constraint
                target = (np.eye(3)[:, i % 3] if design.paths[i // 3] == "reference"
                          else np.zeros(3))
                h = h + np.outer(one, (target - h.sum(axis=0)) / one.sum())
            fir[r, :, :, i] = h
        del err
    return ClosedLoopModel(fir, k1, design.paths, scale_in, base_errors, dt, tuple(seeds))

