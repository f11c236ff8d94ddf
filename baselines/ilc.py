"""Iterative learning control (ILC) over any base controller (docs/ilc.md).

ILC learns a feed-forward for one reference on one plant from repeated trials
of that reference (Arimoto et al. 1984; the survey of Bristow, Tharayil and
Alleyne 2006). Here it is built around a base controller of this package and
sees the stage only through the measured pose, as an experimenter would:

1. **Identification** (:func:`identify_closed_loop`). The closed loop of the
   base is perturbed on the reference itself, one input channel at a time:
   a *reference offset* per axis (serial ILC: the base tracks ``r + f``) and
   an *effort* per axis (parallel ILC: ``u`` added at the plant input, known
   to the base). Each channel is excited twice with independent band-limited
   noise; the difference of the two runs cancels the response to the
   reference and, to first order, the excitation's systematic effect on the
   hysteresis, and a least-squares FIR fit gives the 3 × 6 response ``G`` from
   the inputs to the measured pose, in several independent repeats. With
   integral action in the base, the fit is constrained to the static gain
   ``[I, 0]`` of the loop.
2. **Learning filter** (:func:`learning_filter`). Per frequency, the
   regularised minimum-norm right inverse ``L = Gᴴ (G Gᴴ + δ I)⁻¹`` of the
   mean model (axes scaled by the reference amplitudes), so that the
   learning uses whichever path acts at that frequency: the reference near
   DC, where the base's integral action makes the process sensitivity small,
   and the effort near the zeros of the complementary sensitivity. Per
   frequency it inverts the set of paths (both, or one alone) whose model the
   repeats agree on best among those that can move every axis, weighted down
   where even that one is not trusted,
   and, per axis, where the base's error is the sensor's (the non-repeating
   part, measured from the repeats' unperturbed runs); a zero-phase
   Butterworth Q-filter cuts it at high frequency.
3. **Trials** (:func:`learn_ilc`): ``x_{j+1} = Q (x_j + α L W e_j)`` with
   ``e_j = r − y_meas,j``, each trial with its own noise seed, never the test
   seeds 0–4 (those only evaluate the learned feed-forward,
   :func:`evaluate_ilc`).

On several plants of one design (:func:`learn_and_evaluate`, the scoreboard's
ILC row) the loop is identified and the filter designed once, on the design
plant; every plant then runs its own trials with it, all plants in one
compiled batch per trial, each stopping at its first measured step above
1.05 times the previous trial.

Monotone convergence (Norrlöf and Gunnarsson 2002, Bristow et al. 2006):
the linearised trial-to-trial error map ``e_{j+1} − e_∞ = Q (I − α G L W)
(e_j − e_∞)`` is a contraction in the ℓ2 norm when ``sup_ω σ̄(Q (I − α G L
W)) < 1``; :attr:`LearningFilter.bound` evaluates it on the mean model and
:attr:`LearningFilter.bound_crossval` on each repeat against the filter
designed from the others. Where the weights are zero the map is the identity
(no learning: bound 1), elsewhere it contracts. Below
:attr:`ILCDesign.prior_band_hz`, where the repeats disagree (the base's loop
is then far from linear for the excitation), the identity on the reference
path replaces the model (P-type ILC, which an integrating loop's ``T → I``
at low frequency makes converge); the model cannot certify those
frequencies, so the bounds leave them out and the trials show them.

Conventions: SI inside (m, rad, effort units), series ``(n_steps, 3)``, axis
order ``(Z, theta_x, theta_y)``; the ``n_in = 3 · len(paths)`` input channels
are ordered path by path, each ``(Z, theta_x, theta_y)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import fft as sfft
from scipy import signal
from scipy.linalg import solve_toeplitz

from baselines import LoopBatch, simulate, simulate_batch
from ztt_env import StageParams
from ztt_env.loop.accumulators import accumulated_metrics
from ztt_env.loop.closed_loop import DEFAULT_GUARD
from ztt_env.plant.api import resolve_seeds
from ztt_env.references import DEFAULT_AMPLITUDE, Reference
from ztt_env.validation import check_choice, check_int, check_number, check_vector

if TYPE_CHECKING:
    from baselines import Controller

__all__ = [
    "PATHS",
    "TEST_SEEDS",
    "TRIAL_SEED_BASE",
    "IDENTIFICATION_SEED_BASE",
    "ILCDesign",
    "ClosedLoopModel",
    "LearningFilter",
    "ILCResult",
    "ILCEvaluation",
    "ILCBatchResult",
    "offset_reference",
    "q_response",
    "q_filter",
    "identification_runs",
    "identify_closed_loop",
    "learning_filter",
    "learn_ilc",
    "evaluate_ilc",
    "learning_runs",
    "learn_and_evaluate",
]

#: Input paths of the learned feed-forward: a reference offset (serial ILC) and an
#: effort at the plant input (parallel ILC).
PATHS: tuple[str, ...] = ("reference", "effort")
#: Noise seeds of the test runs (docs/model.md §7): never used to learn.
TEST_SEEDS: range = range(0, 5)
#: Noise seed of trial ``j`` by default: ``TRIAL_SEED_BASE + j``.
TRIAL_SEED_BASE = 70_000
#: Noise seeds of the identification runs by default start here.
IDENTIFICATION_SEED_BASE = 80_000

_AXES_SI = "(Z [m], theta_x [rad], theta_y [rad])"
_EXCITATION_SALT = 0x11C
#: Reach (smallest singular value of ``G L``) from which a path set counts as covering
#: every axis (the regularised inverse gives 0.999 where the model is well conditioned).
_FULL_REACH = 0.9
#: Threads of the learning update's FFTs (one per input or axis column, so the result is
#: the same for any number): every core.
_FFT_WORKERS = -1


@dataclass(frozen=True)
class ILCDesign:
    """Design of the learning: trials, filters and identification experiment.

    The defaults were chosen on ``random`` validation curves (seeds 10 000–19 999,
    docs/ilc.md "How the design was chosen"), never on a test cell.

    Parameters
    ----------
    trials : int
        Learning trials after the base trial (trial 0 runs the base alone), >= 1.
        Default 10.
    gain : float
        Learning gain ``α`` in (0, 1]: the fraction of the error each trial removes
        where the model is exact and trusted. Default 0.5.
    q_bandwidth_hz : float
        Cut-off of the Butterworth filter whose squared magnitude is the zero-phase
        Q-filter [Hz], below Nyquist. Default 1000.
    q_order : int
        Order of that Butterworth filter (the zero-phase Q has twice the order).
        Default 2.
    paths : tuple of str
        Input paths learned, a non-empty subset of :data:`PATHS` in that order:
        ``("reference",)`` is serial ILC, ``("effort",)`` parallel ILC.
        Default both.
    mimo : bool
        Invert the full 3 × n_in model (True) or only its per-axis diagonal
        blocks (False, no coupling). Default True.
    regularization : float
        Tikhonov term ``δ`` of the inverse, on the scaled model, >= 0. Default 1e-3.
    effort_weight : float
        Relative cost of the effort path in the minimum-norm inverse, > 0. Default 1.
    excitation_rms : tuple of 3 float
        RMS of the identification excitation per axis, as a pose (Z [m],
        theta_x [rad], theta_y [rad]); an effort channel gets the effort of that
        static pose. Default (20 nm, 1.2 µrad, 1.2 µrad): about 17 times the
        pose-noise floor.
    excitation_band_hz : float
        Band edge of the excitation (4th-order Butterworth on white noise) [Hz].
        Default 2000.
    identification_repeats : int
        Independent repeats of the identification experiment, >= 2 (their spread
        measures the model's uncertainty, their unperturbed runs the sensor's
        share of the error). Default 4.
    fir_length : int
        Causal lags of the identified FIR [samples], >= 16. Default 2048 (0.2 s).
    fir_noncausal : int
        Non-causal lags of the FIR [samples], >= 0 (the base uses the reference's
        derivatives, taken by central differences). Default 32.
    fir_ridge : float
        Ridge on the FIR normal equations, relative to their diagonal, >= 0.
        Default 1e-3.
    integral_action : bool
        Constrain the FIR to the static gain of a loop with integral action
        (reference → pose ``I``, effort → pose 0). Default True.
    paired : bool
        Difference two excited runs per channel (True) or one excited run and
        the mean unperturbed run (False). Default True.
    trust_full, trust_sigma : float
        Model trust weight: with ``u(ω)`` = ``trust_sigma`` standard errors of the
        mean model through the inverse (the relative model error), the learning
        is full for ``u <= trust_full`` and falls linearly to 0 at ``u = 1``.
        ``trust_sigma = 0`` switches the weight off. Defaults 0.5 and 3.
    prior_band_hz : float
        Below this frequency [Hz], where the model is not trusted or the chosen
        path set cannot move every axis, the learning falls back on the identity
        on the reference path (P-type ILC, ``L = I``: an integrating loop's
        complementary sensitivity tends to ``I`` at low frequency, and
        ``|1 − α T| < 1`` needs only ``Re T > α |T|² / 2``), with the weight
        ``1 − trust · min(1, reach / 0.9)`` (:attr:`LearningFilter.prior`);
        0 switches it off. Default 10.
    snr_weight : bool
        Weight each axis's error per band by ``D / (D + snr_margin · N)``, ``D``
        and ``N`` the repeating and non-repeating power of the base's error.
        Default True.
    snr_margin : float
        See ``snr_weight``, > 0. Default 1.
    band_ratio : float
        Width of the frequency bands (upper over lower edge, > 1) over which the
        weights are averaged. Default 1.1.
    scale : tuple of 3 float
        Axis scale of the model and the inverse (Z [m], theta_x [rad], theta_y
        [rad]). Default
        :data:`ztt_env.references.DEFAULT_AMPLITUDE`.
    """

    trials: int = 10
    gain: float = 0.5
    q_bandwidth_hz: float = 1000.0
    q_order: int = 2
    paths: tuple[str, ...] = PATHS
    mimo: bool = True
    regularization: float = 1e-3
    effort_weight: float = 1.0
    excitation_rms: tuple[float, float, float] = (20e-9, 1.2e-6, 1.2e-6)
    excitation_band_hz: float = 2000.0
    identification_repeats: int = 4
    fir_length: int = 2048
    fir_noncausal: int = 32
    fir_ridge: float = 1e-3
    integral_action: bool = True
    paired: bool = True
    trust_full: float = 0.5
    trust_sigma: float = 3.0
    prior_band_hz: float = 10.0
    snr_weight: bool = True
    snr_margin: float = 1.0
    band_ratio: float = 1.1
    scale: tuple[float, float, float] = tuple(float(x) for x in DEFAULT_AMPLITUDE)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "trials", check_int("trials", self.trials, 1))
        s(self, "gain", check_number("gain", self.gain, 0.0, 1.0, lo_open=True))
        s(self, "q_bandwidth_hz", check_number("q_bandwidth_hz", self.q_bandwidth_hz, 0.0,
                                               lo_open=True, unit="Hz"))
        s(self, "q_order", check_int("q_order", self.q_order, 1, 8))
        paths = tuple(self.paths) if not isinstance(self.paths, str) else (self.paths,)
        for p in paths:
            check_choice("path", p, PATHS)
        if not paths or len(set(paths)) != len(paths) or list(paths) != sorted(
                paths, key=PATHS.index):
            raise ValueError(f"paths={self.paths!r} must be a non-empty subset of {PATHS} in "
                             "that order")
        s(self, "paths", paths)
        for name in ("mimo", "integral_action", "paired", "snr_weight"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name}={getattr(self, name)!r} must be a bool")
            s(self, name, bool(getattr(self, name)))
        s(self, "regularization", check_number("regularization", self.regularization, 0.0))
        s(self, "effort_weight", check_number("effort_weight", self.effort_weight, 0.0,
                                              lo_open=True))
        s(self, "excitation_rms", tuple(float(x) for x in check_vector(
            "excitation_rms", self.excitation_rms, positive=True, what=_AXES_SI)))
        s(self, "excitation_band_hz", check_number("excitation_band_hz",
                                                   self.excitation_band_hz, 0.0,
                                                   lo_open=True, unit="Hz"))
        s(self, "identification_repeats", check_int("identification_repeats",
                                                    self.identification_repeats, 2))
        s(self, "fir_length", check_int("fir_length", self.fir_length, 16))
        s(self, "fir_noncausal", check_int("fir_noncausal", self.fir_noncausal, 0))
        s(self, "fir_ridge", check_number("fir_ridge", self.fir_ridge, 0.0))
        s(self, "trust_full", check_number("trust_full", self.trust_full, 0.0, 1.0,
                                           hi_open=True))
        s(self, "trust_sigma", check_number("trust_sigma", self.trust_sigma, 0.0))
        s(self, "prior_band_hz", check_number("prior_band_hz", self.prior_band_hz, 0.0,
                                              unit="Hz"))
        s(self, "snr_margin", check_number("snr_margin", self.snr_margin, 0.0, lo_open=True))
        s(self, "band_ratio", check_number("band_ratio", self.band_ratio, 1.0, lo_open=True))
        s(self, "scale", tuple(float(x) for x in check_vector(
            "scale", self.scale, positive=True, what=_AXES_SI)))

    @property
    def n_inputs(self) -> int:
        """Number of input channels, ``3 · len(paths)``."""
        return 3 * len(self.paths)

    def to_dict(self) -> dict[str, Any]:
        """Return the design as a JSON-serialisable dictionary."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in fields(self)}

    def replace(self, **changes: Any) -> ILCDesign:
        """Return a copy with some fields changed (validated)."""
        return ILCDesign(**{**{f.name: getattr(self, f.name) for f in fields(self)}, **changes})


# ---------------------------------------------------------------------------------------
# signals


def _derivatives(f: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference velocity and acceleration of ``f`` (zero outside the series)."""
    z = np.zeros((1, f.shape[1]))
    fp = np.vstack([z, f, z])
    return (fp[2:] - fp[:-2]) / (2.0 * dt), (fp[2:] - 2.0 * fp[1:-1] + fp[:-2]) / (dt * dt)


def offset_reference(reference: Reference, offset: np.ndarray) -> Reference:
    """Return the reference ``r + f`` that serial ILC makes the base track.

    Parameters
    ----------
    reference : Reference
        The reference ``r``.
    offset : numpy.ndarray, shape (n_steps, 3)
        The offset ``f`` [m, rad]; its velocity and acceleration are central
        differences (zero before the first and after the last sample), so that
        the map from ``f`` to the pose is time-invariant.

    Returns
    -------
    Reference
        Same name with ``"+ilc"``, metric window and ``info``.
    """
    f = np.asarray(offset, dtype=float)
    if f.shape != reference.pos.shape:
        raise ValueError(f"offset must have shape {reference.pos.shape}, got {f.shape}")
    vel, acc = _derivatives(f, reference.dt)
    return Reference(reference.name + "+ilc", reference.dt, reference.pos + f,
                     reference.vel + vel, reference.acc + acc, reference.metric_start,
                     dict(reference.info))


def q_response(freqs_hz: np.ndarray, dt: float, bandwidth_hz: float,
               order: int = 2) -> np.ndarray:
    """Return the zero-phase Q-filter's response ``|B(e^{jωdt})|²`` at ``freqs_hz``.

    ``B`` is the digital Butterworth low-pass of ``order`` and cut-off
    ``bandwidth_hz`` (``scipy.signal.butter``); applying it forward and backward
    (``scipy.signal.sosfiltfilt``) has this real, non-negative response.

    Parameters
    ----------
    freqs_hz : numpy.ndarray
        Frequencies [Hz].
    dt : float
        Sample period [s].
    bandwidth_hz : float
        Cut-off [Hz], below Nyquist.
    order : int
        Butterworth order.

    Returns
    -------
    numpy.ndarray
        Same shape as ``freqs_hz``, in [0, 1].
    """
    fs = 1.0 / dt
    check_number("bandwidth_hz", bandwidth_hz, 0.0, fs / 2.0, lo_open=True, hi_open=True,
                 unit="Hz")
    sos = signal.butter(int(order), float(bandwidth_hz), fs=fs, output="sos")
    _, h = signal.sosfreqz(sos, worN=np.asarray(freqs_hz, dtype=float).ravel(), fs=fs)
    return (np.abs(h) ** 2).reshape(np.shape(freqs_hz))


def _q_pad(dt: float, bandwidth_hz: float) -> int:
    return max(64, int(np.ceil(10.0 / (bandwidth_hz * dt))))


def q_filter(x: np.ndarray, dt: float, bandwidth_hz: float, order: int = 2) -> np.ndarray:
    """Apply the zero-phase Q-filter along axis 0 (zero-padded, no phase shift).

    Parameters
    ----------
    x : numpy.ndarray, shape (n_steps, ...)
        Series.
    dt, bandwidth_hz, order
        As in :func:`q_response`.

    Returns
    -------
    numpy.ndarray
        The filtered series, same shape: the forward-backward Butterworth of
        ``scipy.signal.sosfiltfilt`` with zero initial and final conditions.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    m = sfft.next_fast_len(n + 2 * _q_pad(dt, bandwidth_hz), real=True)
    q = q_response(sfft.rfftfreq(m, dt), dt, bandwidth_hz, order)
    shape = (-1,) + (1,) * (x.ndim - 1)
    return sfft.irfft(sfft.rfft(x, n=m, axis=0) * q.reshape(shape), n=m, axis=0)[:n]


def _excitation(n: int, dt: float, band_hz: float, seed: int) -> np.ndarray:
    """Unit-RMS band-limited noise, tapered to rest at both ends, shape (n,)."""
    rng = np.random.default_rng([int(seed), _EXCITATION_SALT])
    x = rng.standard_normal(n)
    band = min(float(band_hz), 0.45 / dt)
    x = signal.sosfiltfilt(signal.butter(4, band, fs=1.0 / dt, output="sos"), x)
    m = max(1, min(n // 10, 2000))
    w = np.ones(n)
    w[:m] = 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
    w[n - m:] = np.minimum(w[n - m:], w[:m][::-1])
    x = x * w
    return x / np.sqrt(np.mean(x ** 2))


def _xcorr(a: np.ndarray, b: np.ndarray, neg: int, pos: int) -> np.ndarray:
    """``c[τ] = Σ_t b[t] a[t − τ]`` for ``τ = −neg … pos``; ``a`` (n,), ``b`` (n, k)."""
    m = sfft.next_fast_len(a.shape[0] + max(neg, pos) + 1, real=True)
    c = sfft.irfft(np.conj(sfft.rfft(a, n=m))[:, None] * sfft.rfft(b, n=m, axis=0), n=m,
                   axis=0)
    return np.concatenate([c[m - neg:], c[:pos + 1]]) if neg else c[:pos + 1]


def _band_mean(x: np.ndarray, freqs: np.ndarray, ratio: float) -> np.ndarray:
    """Average ``x`` (nf, k) over log-spaced bands (upper/lower edge ``ratio``, >= 3 bins)."""
    nf = len(freqs)
    df = freqs[1] - freqs[0]
    idx = np.empty(nf, dtype=np.int64)
    lo = b = 0
    while lo < nf:
        hi = min(nf, max(lo + 3, int(np.ceil(max(freqs[lo], df) * ratio / df))))
        idx[lo:hi] = b
        lo = hi
        b += 1
    cnt = np.bincount(idx, minlength=b)
    out = np.empty_like(x)
    for k in range(x.shape[1]):
        out[:, k] = (np.bincount(idx, weights=x[:, k], minlength=b) / cnt)[idx]
    return out


# ---------------------------------------------------------------------------------------
# runs


def _check_seeds(name: str, seeds: Sequence[int], n: int) -> tuple[int, ...]:
    out = tuple(int(check_int(f"{name}[{i}]", s, 0)) for i, s in enumerate(seeds))
    if len(out) < n:
        raise ValueError(f"{name} needs {n} seeds, got {len(out)}")
    bad = sorted(set(out) & set(TEST_SEEDS))
    if bad:
        raise ValueError(f"{name} contains the test noise seeds {bad}; ILC never learns on "
                         f"seeds {TEST_SEEDS.start}–{TEST_SEEDS.stop - 1} (docs/model.md §7)")
    return out[:n]


def _split(x: np.ndarray, paths: tuple[str, ...]) -> tuple[np.ndarray | None, np.ndarray | None]:
    off = eff = None
    for k, p in enumerate(paths):
        block = np.ascontiguousarray(x[:, 3 * k:3 * k + 3])
        if p == "reference":
            off = block
        else:
            eff = block
    return off, eff


def _run(reference: Reference, x: np.ndarray, paths: tuple[str, ...], controller: Controller,
         params: StageParams, seed: int) -> Any:
    off, eff = _split(x, paths)
    ref = reference if off is None else offset_reference(reference, off)
    return simulate(ref, controller, params, seed=seed, residual=eff)


def _rmse(err: np.ndarray, start: int) -> np.ndarray:
    return np.sqrt(np.mean(err[start:] ** 2, axis=0))


#: An ILC's inputs on samples ``lo:hi`` of a batch of runs: ``get(lo, hi)`` returns
#: (n_runs, hi - lo, n_in), path by path (see :func:`_run_batch`).
_Inputs = Callable[[int, int], np.ndarray]
#: Samples x axes of each array recorded per chunk of a batch (about 100 MB).
_CHUNK_VALUES = 1 << 22


@dataclass(frozen=True)
class _Runs:
    """Metrics of a batch of runs against the reference ``r`` itself (not ``r + f``), SI."""

    rmse_measured: np.ndarray     # (n_runs, 3)
    rmse_true: np.ndarray         # (n_runs, 3)
    saturation_count: np.ndarray  # (n_runs,)
    probe_out_count: np.ndarray   # (n_runs,)
    diverged: np.ndarray          # (n_runs,)
    error: np.ndarray | None      # (n_runs, n_steps, 3): r - y_meas, when asked for


def _chunk_inputs(get: _Inputs, n: int, a: int, b: int, paths: tuple[str, ...],
                  dt: float) -> tuple[np.ndarray | None, ...]:
    """Offset, its velocity and acceleration, and effort on samples ``a:b``.

    The offset's derivatives are the central differences of
    :func:`offset_reference` (zero outside ``[0, n)``), so a chunked batch runs
    exactly what :func:`_run` runs.
    """
    lo, hi = max(a - 1, 0), min(b + 1, n)
    x = get(lo, hi)
    off = vel = acc = eff = None
    for k, p in enumerate(paths):
        cols = slice(3 * k, 3 * k + 3)
        if p == "effort":
            eff = np.ascontiguousarray(x[:, a - lo:a - lo + b - a, cols])
            continue
        f = np.zeros((x.shape[0], b - a + 2, 3))
        f[:, lo - a + 1:hi - a + 1] = x[:, :, cols]
        off = f[:, 1:-1]
        vel = (f[:, 2:] - f[:, :-2]) / (2.0 * dt)
        acc = (f[:, 2:] - 2.0 * off + f[:, :-2]) / (dt * dt)
    return off, vel, acc, eff


def _run_batch(reference: Reference, controller: Controller, plants: Sequence[StageParams],
               seeds: Sequence[int] | np.ndarray, inputs: _Inputs | None,
               paths: tuple[str, ...], *, errors: bool = False) -> _Runs:
    """Run ``len(plants)`` runs of ``reference`` in one compiled batch, chunked in time.

    Run ``i`` is what ``_run(reference, x_i, paths, controller, plants[i], seeds[i])``
    runs (the compiled loop and noise stream of :func:`baselines.simulate`), with
    ``x_i`` its rows of ``inputs``; the RMSEs are against ``reference`` itself, as
    :func:`learn_ilc` measures a trial. Pass the same plant object for runs
    that share a plant: it is packed once.

    Parameters
    ----------
    inputs : callable or None
        ``inputs(lo, hi)``: the ILC's inputs of samples ``lo:hi``, shape
        (n_runs, hi - lo, n_in); None: the base alone.
    errors : bool
        Also return every run's measured error ``r − y_meas`` (n_runs, n_steps, 3) [m, rad].
    """
    n_runs, n, ms, dt = len(plants), reference.n_steps, reference.metric_start, reference.dt
    batch = LoopBatch(list(plants), [controller] * n_runs,
                      resolve_seeds(np.asarray(seeds, dtype=np.int64), n_runs))
    chunk = max(1024, min(n, _CHUNK_VALUES // n_runs))
    zeros = np.zeros(n_runs, dtype=np.int64)
    per_run = np.arange(n_runs, dtype=np.int64)
    sse_m, sse_t = np.zeros((n_runs, 3)), np.zeros((n_runs, 3))
    err = np.empty((n_runs, n, 3)) if errors else None
    no_res = np.zeros((n_runs, 0, 3))
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        r = reference.pos[a:b]
        off = vel = acc = eff = None
        if inputs is not None:
            off, vel, acc, eff = _chunk_inputs(inputs, n, a, b, paths, dt)
        if off is None or vel is None or acc is None:
            pos, rv, ra, idx = (r[None], reference.vel[a:b][None], reference.acc[a:b][None],
                                zeros)
        else:
            pos, rv, ra, idx = (r[None] + off, reference.vel[a:b][None] + vel,
                                reference.acc[a:b][None] + acc, per_run)
        out = batch.run(np.ascontiguousarray(pos), np.ascontiguousarray(rv),
                        np.ascontiguousarray(ra), idx, zeros, b - a,
                        no_res if eff is None else eff, np.full(n_runs, ms - a, dtype=np.int64),
                        DEFAULT_GUARD, record=True)
        if out is None:
            raise RuntimeError("the compiled loop returned no recorded arrays")
        em = r[None] - out["q_meas"]
        w = max(ms - a, 0)
        sse_m += np.sum(em[:, w:] ** 2, axis=1)
        sse_t += np.sum((r[None, w:] - out["q_true"][:, w:]) ** 2, axis=1)
        if err is not None:
            err[:, a:b] = em
        del out, em
    m = accumulated_metrics(batch.acc)
    n_win = max(n - ms, 1)
    return _Runs(np.sqrt(sse_m / n_win), np.sqrt(sse_t / n_win),
                 np.asarray(m["saturation_count"], dtype=np.int64).reshape(n_runs),
                 np.asarray(m["probe_out_count"], dtype=np.int64).reshape(n_runs),
                 np.asarray(m["diverged"], dtype=bool).reshape(n_runs), err)


def _rows(x: np.ndarray, rows: np.ndarray) -> _Inputs:
    """Return the inputs ``x[rows[i]]`` of run ``i`` chunk by chunk (``x``: plant, sample, in)."""
    return lambda lo, hi: x[rows, lo:hi]


# ---------------------------------------------------------------------------------------
# identification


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
    seeds = _check_seeds("seeds", range(IDENTIFICATION_SEED_BASE,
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
    base_errors = _run_batch(reference, controller, [params] * rep, seeds[:rep], None,
                             design.paths, errors=True).error
    if base_errors is None:
        raise RuntimeError("the batch returned no errors")
    e0 = base_errors.mean(axis=0)
    per = 2 if design.paired else 1
    fir = np.zeros((rep, nlag, 3, ni))
    for r in range(rep):
        sd = seeds[rep + r * per * ni:rep + (r + 1) * per * ni]
        chan = np.repeat(np.arange(ni), per)
        exc = np.stack([_excitation(n, dt, design.excitation_band_hz, s) * amp[c]
                        for s, c in zip(sd, chan, strict=True)])

        def get(lo: int, hi: int, exc: np.ndarray = exc, chan: np.ndarray = chan) -> np.ndarray:
            x = np.zeros((len(chan), hi - lo, ni))
            x[np.arange(len(chan)), :, chan] = exc[:, lo:hi] * scale_in[chan][:, None]
            return x

        err = _run_batch(reference, controller, [params] * len(sd), sd, get, design.paths,
                         errors=True).error
        if err is None:
            raise RuntimeError("the batch returned no errors")
        for i in range(ni):
            if design.paired:  # y_a - y_b = (r - y_b) - (r - y_a)
                dy, p = err[2 * i + 1] - err[2 * i], exc[2 * i] - exc[2 * i + 1]
            else:
                dy, p = e0 - err[i], exc[i]
            ac = _xcorr(p, p[:, None], 0, nlag - 1)[:, 0]
            ac[0] *= 1.0 + design.fir_ridge
            sol = solve_toeplitz(ac, np.column_stack([_xcorr(p, dy, k1, k2), np.ones(nlag)]))
            h, one = sol[:, :3], sol[:, 3]
            if design.integral_action:  # Σ h = target: the least-squares fit under that constraint
                target = (np.eye(3)[:, i % 3] if design.paths[i // 3] == "reference"
                          else np.zeros(3))
                h = h + np.outer(one, (target - h.sum(axis=0)) / one.sum())
            fir[r, :, :, i] = h
        del err
    return ClosedLoopModel(fir, k1, design.paths, scale_in, base_errors, dt, tuple(seeds))


# ---------------------------------------------------------------------------------------
# learning filter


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
        n, m, w = self._n, self._m, _FFT_WORKERS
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
        uncs = np.stack([_band_mean((design.trust_sigma * _sigma_max(se[:, :, cols])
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
        cover = trust * np.clip(reach[pick, rows] / _FULL_REACH, 0.0, 1.0)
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
    pad = max(md // 2, _q_pad(dt, design.q_bandwidth_hz), n // 8)
    m = sfft.next_fast_len(n + 2 * pad, real=True)
    ft = sfft.rfftfreq(m, dt)
    q_trial = q_response(ft, dt, design.q_bandwidth_hz, design.q_order)
    if design.snr_weight:
        spec = sfft.rfft(model.base_errors, n=m, axis=1)
        mean = spec.mean(axis=0)
        noise = np.sum(np.abs(spec - mean[None]) ** 2, axis=0) / (rep - 1)
        del spec
        pm = _band_mean(np.abs(mean) ** 2, ft, design.band_ratio)
        pn = _band_mean(noise, ft, design.band_ratio)
        det = np.maximum(pm - pn / rep, 0.0)
        den = det + design.snr_margin * pn
        snr_trial = np.divide(det, den, out=np.zeros_like(det), where=den > 0)
    else:
        snr_trial = np.ones((len(ft), 3))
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
    # SI learning filter as a lag-centred FIR of md taps
    l_si = linv * (model.input_scale * din)[None, :, None] / d[None, None, :]
    fir = np.fft.fftshift(sfft.irfft(l_si, n=md, axis=0), axes=0)
    # on the trial grid, lag k - md // 2 of that FIR at index (k - md // 2) mod m
    lag0 = md // 2
    h = np.zeros((m,) + fir.shape[1:])
    h[:md - lag0] = fir[lag0:]
    h[m - lag0:] = fir[:lag0]
    l_trial = sfft.rfft(h, axis=0)
    del h
    return LearningFilter(design, freqs, g, linv, trust, unc, used, wprior, snr, q, bound, worst,
                          rate,
                          _l_trial=l_trial, _m=m, _q_trial=q_trial,
                          _snr_trial=snr_trial, _n=n)


# ---------------------------------------------------------------------------------------
# learning and evaluation


@dataclass(frozen=True, eq=False)
class ILCResult:
    """What :func:`learn_ilc` learned, and how each trial went.

    Attributes
    ----------
    reference : Reference
        The reference learned.
    controller : str
        Name of the base.
    design : ILCDesign
    inputs : numpy.ndarray, shape (n_steps, n_in)
        The learned feed-forward: the inputs of the last trial run (trial
        ``trials``, or the last one before a divergence), path by path:
        reference offset [m, rad], effort [effort units].
    rmse_measured, rmse_true : numpy.ndarray, shape (trials + 1, 3)
        Measured- and true-pose RMSE of every trial over the reference proper
        [m, rad]; row 0 is the base alone.
    saturation_count : numpy.ndarray of int, shape (trials + 1,)
    diverged : numpy.ndarray of bool, shape (trials + 1,)
        Trials whose run left the divergence guard (learning stops at the first).
    seeds : tuple of int
        Noise seed of every trial.
    model : ClosedLoopModel
    filter : LearningFilter
    """

    reference: Reference
    controller: str
    design: ILCDesign
    inputs: np.ndarray
    rmse_measured: np.ndarray
    rmse_true: np.ndarray
    saturation_count: np.ndarray
    diverged: np.ndarray
    seeds: tuple[int, ...]
    model: ClosedLoopModel
    filter: LearningFilter

    @property
    def offset(self) -> np.ndarray | None:
        """Learned reference offset (n_steps, 3) [m, rad], or None without that path."""
        return _split(self.inputs, self.design.paths)[0]

    @property
    def effort(self) -> np.ndarray | None:
        """Learned effort (n_steps, 3) [effort units], or None without that path."""
        return _split(self.inputs, self.design.paths)[1]

    def shaped_reference(self) -> Reference:
        """Return the reference the base tracks with the learned offset (``r`` without one)."""
        off = self.offset
        return self.reference if off is None else offset_reference(self.reference, off)

    def step_ratios(self) -> np.ndarray:
        """Return each trial's measured RMSE over the previous one's, shape (trials, 3)."""
        return self.rmse_measured[1:] / self.rmse_measured[:-1]


def learn_ilc(reference: Reference, controller: Controller,
              params: StageParams | None = None, *, design: ILCDesign | None = None,
              seeds: Sequence[int] | None = None,
              identification_seeds: Sequence[int] | None = None,
              model: ClosedLoopModel | None = None) -> ILCResult:
    """Learn a feed-forward for ``reference`` over ``design.trials`` trials.

    Parameters
    ----------
    reference : Reference
    controller : Controller
        The base (any :mod:`baselines` controller).
    params : StageParams, optional
        Plant (default ``StageParams()``).
    design : ILCDesign, optional
        Default ``ILCDesign()``.
    seeds : sequence of int, optional
        Noise seed of each trial, ``trials + 1`` of them, none in :data:`TEST_SEEDS`;
        default ``TRIAL_SEED_BASE + j``.
    identification_seeds : sequence of int, optional
        For :func:`identify_closed_loop` (when ``model`` is not given).
    model : ClosedLoopModel, optional
        An identification of this reference, base and plant to reuse.

    Returns
    -------
    ILCResult
    """
    design = ILCDesign() if design is None else design
    params = StageParams() if params is None else params
    seeds = _check_seeds("seeds", range(TRIAL_SEED_BASE, TRIAL_SEED_BASE + design.trials + 1)
                         if seeds is None else seeds, design.trials + 1)
    if model is None:
        model = identify_closed_loop(reference, controller, params, design=design,
                                     seeds=identification_seeds)
    elif model.n_steps != reference.n_steps:
        raise ValueError(f"the model was identified on {model.n_steps} samples, the reference "
                         f"has {reference.n_steps}")
    filt = learning_filter(model, design)
    n, ms = reference.n_steps, reference.metric_start
    x = np.zeros((n, design.n_inputs))
    nt = design.trials + 1
    rm, rt = np.full((nt, 3), np.nan), np.full((nt, 3), np.nan)
    sat = np.zeros(nt, dtype=np.int64)
    div = np.zeros(nt, dtype=bool)
    learned = x
    for j in range(nt):
        res = _run(reference, x, design.paths, controller, params, seeds[j])
        e = reference.pos - res.q_meas
        rm[j] = _rmse(e, ms)
        rt[j] = _rmse(reference.pos - res.q_true, ms)
        sat[j] = res.metrics.saturation_count
        div[j] = res.diverged
        if res.diverged:
            break
        learned = x
        if j < nt - 1:
            x = filt.update(x, e)
    return ILCResult(reference, controller.name, design, learned, rm, rt, sat, div, seeds,
                     model, filt)


@dataclass(frozen=True)
class ILCEvaluation:
    """The learned feed-forward and its base on the same noise seeds (SI, per seed and axis).

    Attributes
    ----------
    seeds : tuple of int
    rmse_measured, rmse_true : numpy.ndarray, shape (n_seeds, 3)
        With the learned feed-forward, against the original reference [m, rad].
    base_rmse_measured, base_rmse_true : numpy.ndarray, shape (n_seeds, 3)
        The base alone.
    saturation_count, base_saturation_count : numpy.ndarray of int, shape (n_seeds,)
    diverged, base_diverged : numpy.ndarray of bool, shape (n_seeds,)
    """

    seeds: tuple[int, ...]
    rmse_measured: np.ndarray
    rmse_true: np.ndarray
    base_rmse_measured: np.ndarray
    base_rmse_true: np.ndarray
    saturation_count: np.ndarray
    base_saturation_count: np.ndarray
    diverged: np.ndarray
    base_diverged: np.ndarray

    @property
    def ratio_true(self) -> np.ndarray:
        """Mean true RMSE over the seeds, ILC over base, per axis (3,)."""
        return self.rmse_true.mean(axis=0) / self.base_rmse_true.mean(axis=0)

    @property
    def ratio_measured(self) -> np.ndarray:
        """Mean measured RMSE over the seeds, ILC over base, per axis (3,)."""
        return self.rmse_measured.mean(axis=0) / self.base_rmse_measured.mean(axis=0)


def evaluate_ilc(result: ILCResult, controller: Controller, params: StageParams | None = None,
                 seeds: Sequence[int] = TEST_SEEDS) -> ILCEvaluation:
    """Run the learned feed-forward and the base alone on ``seeds`` (default the test seeds).

    Parameters
    ----------
    result : ILCResult
    controller : Controller
        The base it was learned over.
    params : StageParams, optional
        Plant (default ``StageParams()``).
    seeds : sequence of int
        Noise seeds (default :data:`TEST_SEEDS`, 0–4).

    Returns
    -------
    ILCEvaluation
        The base runs are one :func:`baselines.simulate_batch` call.
    """
    params = StageParams() if params is None else params
    seeds = tuple(int(s) for s in seeds)
    ref, ms = result.reference, result.reference.metric_start
    rm, rt, sat, div = [], [], [], []
    for s in seeds:
        res = _run(ref, result.inputs, result.design.paths, controller, params, s)
        rm.append(_rmse(ref.pos - res.q_meas, ms))
        rt.append(_rmse(ref.pos - res.q_true, ms))
        sat.append(res.metrics.saturation_count)
        div.append(res.diverged)
    base = simulate_batch(ref, controller, params, seeds=list(seeds))
    return ILCEvaluation(seeds, np.array(rm), np.array(rt), base.rmse_measured,
                         base.rmse_true, np.array(sat), np.asarray(base.saturation_count),
                         np.array(div), np.asarray(base.diverged))



# ---------------------------------------------------------------------------------------
# many plants


@dataclass(frozen=True, eq=False)
class ILCBatchResult:
    """What :func:`learn_and_evaluate` measured: the evaluation runs and the trials behind them.

    The first five attributes are those of :class:`baselines.BatchResult`: the
    metrics of the evaluation runs, against the original reference.

    Attributes
    ----------
    rmse_true, rmse_measured : numpy.ndarray, shape (n_runs, 3)
        True- and measured-pose RMSE of each evaluation run [m, rad].
    saturation_count, probe_out_count : numpy.ndarray of int, shape (n_runs,)
        Samples with an amplifier clipped / a probe out of range, in the evaluation run.
    diverged : numpy.ndarray of bool, shape (n_runs,)
    trial_rmse_measured, trial_rmse_true : numpy.ndarray, shape (n_runs, trials + 1, 3)
        The trials of the plant a run learned on [m, rad]; row 0 is the base
        alone; NaN for trials not run (that plant stopped learning). Nothing
        is chosen on the true RMSE; it is recorded for the reports.
    trials_run : numpy.ndarray of int, shape (n_runs,)
        Learning trials that plant passed (``trials`` unless it stopped).
    kept_trial : numpy.ndarray of int, shape (n_runs,)
        The trial whose inputs the evaluation run plays (0: the base alone).
    learned_on : numpy.ndarray of int, shape (n_runs,)
        The run whose plant the feed-forward was learned on.
    filter : LearningFilter
        The learning filter, designed once on the design plant.
    simulated_runs : int
        Closed-loop runs simulated: identification, trials and evaluation.
    """

    rmse_true: np.ndarray
    rmse_measured: np.ndarray
    saturation_count: np.ndarray
    probe_out_count: np.ndarray
    diverged: np.ndarray
    trial_rmse_measured: np.ndarray
    trial_rmse_true: np.ndarray
    trials_run: np.ndarray
    kept_trial: np.ndarray
    learned_on: np.ndarray
    filter: LearningFilter
    simulated_runs: int

    def step_ratios(self) -> np.ndarray:
        """Return each trial's measured RMSE over the previous one's, shape (n_runs, trials, 3)."""
        return self.trial_rmse_measured[:, 1:] / self.trial_rmse_measured[:, :-1]


def learning_runs(plants: Sequence[StageParams]) -> np.ndarray:
    """Return, per run, the index of the run whose plant it learns on.

    Runs that share a plant learn once, on the first run of that plant. A
    plant without sensor noise and ADC that is another run's plant with them
    switched off plays that plant's feed-forward: it is the same stage run
    without the sensor (the scoreboard's noise-free runs). Any other plant
    learns on its own.

    Parameters
    ----------
    plants : sequence of StageParams

    Returns
    -------
    numpy.ndarray of int64, shape (len(plants),)
    """
    first: dict[StageParams, int] = {}
    for i, p in enumerate(plants):
        first.setdefault(p, i)
    quiet = {p.replace(sensor_noise=False, quantization=False): i for p, i in first.items()
             if p.sensor_noise or p.quantization}
    return np.array([quiet[p] if not (p.sensor_noise or p.quantization) and p in quiet
                     else first[p] for p in plants], dtype=np.int64)


def learn_and_evaluate(reference: Reference, controller: Controller,
                       plants: Sequence[StageParams], seeds: Sequence[int], *,
                       trials: int = 10,
                       training_seeds: np.ndarray | Sequence[Sequence[int]],
                       design: ILCDesign | None = None,
                       identification_seeds: Sequence[int] | None = None,
                       design_plant: StageParams | None = None,
                       step_limit: float = 1.05) -> ILCBatchResult:
    """Learn a feed-forward on every plant over ``controller``, then run it once per run.

    What a practitioner does with several stages of one design: the closed
    loop is identified and the learning filter designed once, on the design
    plant (:func:`identify_closed_loop`, :func:`learning_filter`: 52 runs with
    the default design); then every distinct plant runs its own trials with
    that filter, all plants in one compiled batch per trial. On each plant,
    learning stops at the first trial whose measured score (the mean over the
    axes of its measured RMSE over the base trial's) exceeds ``step_limit``
    times the previous trial's, or that diverges; that plant then keeps its
    trial with the lowest measured score so far. A plant that passes every
    trial keeps the last, as :func:`learn_ilc` does. Finally run ``i`` plays
    its plant's feed-forward once with the noise seed ``seeds[i]`` (one batch).

    Parameters
    ----------
    reference : Reference
        The trajectory to learn.
    controller : Controller
        The base (any :mod:`baselines` controller, any gains).
    plants : sequence of StageParams, length n_runs
        Plant of each evaluation run; which runs learn together:
        :func:`learning_runs`.
    seeds : sequence of int, length n_runs
        Noise seed of each evaluation run.
    trials : int
        Learning trials after the base trial, >= 1 (replaces ``design.trials``).
    training_seeds : array_like of int, shape (n_runs, trials + 1)
        Noise seeds of trials 0 … ``trials``; a plant uses the row of the run
        it learns on. None may be in :data:`TEST_SEEDS` or in ``seeds``.
    design : ILCDesign, optional
        Default ``ILCDesign()``.
    identification_seeds : sequence of int, optional
        For :func:`identify_closed_loop` (default ``IDENTIFICATION_SEED_BASE + k``).
    design_plant : StageParams, optional
        Where the loop is identified and the filter designed (default the
        plant of the first run).
    step_limit : float
        Largest measured score of a trial over the previous trial's before a
        plant stops learning, >= 1. Default 1.05.

    Returns
    -------
    ILCBatchResult

    Raises
    ------
    ValueError
        In one line naming the argument: lengths that differ, training seeds
        of the wrong shape or among the test or evaluation seeds, ``trials <
        1``, ``step_limit < 1``.
    """
    plants = list(plants)
    n_runs = len(plants)
    if n_runs < 1:
        raise ValueError("plants must not be empty")
    if len(seeds) != n_runs:
        raise ValueError(f"seeds has {len(seeds)} entries for {n_runs} plants")
    seeds = [check_int(f"seeds[{i}]", s, 0) for i, s in enumerate(seeds)]
    trials = check_int("trials", trials, 1)
    step_limit = check_number("step_limit", step_limit, 1.0)
    design = (ILCDesign() if design is None else design).replace(trials=trials)
    ts = np.asarray(training_seeds)
    if ts.shape != (n_runs, trials + 1) or not np.issubdtype(ts.dtype, np.integer):
        raise ValueError(f"training_seeds must be integers of shape ({n_runs}, {trials + 1}) "
                         f"(runs x trials 0..{trials}), got shape {ts.shape}")
    clash = sorted(set(ts.ravel().tolist()) & (set(seeds) | set(TEST_SEEDS)))
    if clash:
        raise ValueError(f"training_seeds contains evaluation or test noise seeds {clash[:5]}; "
                         "ILC never learns on the seeds it is evaluated on")
    learned_on = learning_runs(plants)
    learners = np.unique(learned_on)
    n_learn, n, nt = len(learners), reference.n_steps, trials + 1
    model = identify_closed_loop(reference, controller,
                                 plants[int(learners[0])] if design_plant is None
                                 else design_plant, design=design, seeds=identification_seeds)
    filt = learning_filter(model, design)
    runs = identification_runs(design)
    lplants = [plants[int(i)] for i in learners]
    x = np.zeros((n_learn, n, design.n_inputs))  # the inputs of the next trial, then the kept
    best_x = np.zeros_like(x)
    rm, rt = np.full((n_learn, nt, 3), np.nan), np.full((n_learn, nt, 3), np.nan)
    score = np.full((n_learn, nt), np.nan)
    best = np.zeros(n_learn, dtype=np.int64)
    kept = np.zeros(n_learn, dtype=np.int64)
    passed = np.zeros(n_learn, dtype=np.int64)
    active = np.arange(n_learn)
    for j in range(nt):
        res = _run_batch(reference, controller, [lplants[k] for k in active],
                         ts[learners[active], j], _rows(x, active), design.paths,
                         errors=j < nt - 1)
        runs += len(active)
        rm[active, j], rt[active, j] = res.rmse_measured, res.rmse_true
        score[active, j] = np.mean(res.rmse_measured
                                   / np.maximum(rm[active, 0], np.finfo(float).tiny), axis=1)
        going = []
        for a, k in enumerate(active):
            if res.diverged[a] or (j > 0 and not score[k, j] <= step_limit * score[k, j - 1]):
                kept[k] = best[k]  # stopped: the best trial so far by measured score
                x[k] = best_x[k]
                continue
            passed[k] = j
            kept[k] = j
            if j == nt - 1:
                continue
            if score[k, j] < score[k, best[k]]:
                best[k] = j
                best_x[k] = x[k]
            if res.error is None:
                raise RuntimeError("the batch returned no errors")
            x[k] = filt.update(x[k], res.error[a])
            going.append(k)
        del res
        active = np.asarray(going, dtype=np.int64)
        if not len(active):
            break
    del best_x
    plant_of = np.searchsorted(learners, learned_on)
    ev = _run_batch(reference, controller, plants, seeds, _rows(x, plant_of), design.paths)
    runs += n_runs
    return ILCBatchResult(ev.rmse_true, ev.rmse_measured, ev.saturation_count,
                          ev.probe_out_count, ev.diverged, rm[plant_of], rt[plant_of],
                          passed[plant_of], kept[plant_of], learned_on, filt, runs)
