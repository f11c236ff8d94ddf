"""ILC's signals: the offset reference, the zero-phase Q-filter, the excitation, correlations."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import fft as sfft
from scipy import signal

from baselines.ilc.design import EXCITATION_SALT, TEST_SEEDS
from ztt_env.references import Reference
from ztt_env.validation import check_int, check_number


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


def q_pad(dt: float, bandwidth_hz: float) -> int:
    """Return the samples of padding at each end of the Q-filter (10 time constants)."""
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
    m = sfft.next_fast_len(n + 2 * q_pad(dt, bandwidth_hz), real=True)
    q = q_response(sfft.rfftfreq(m, dt), dt, bandwidth_hz, order)
    shape = (-1,) + (1,) * (x.ndim - 1)
    return sfft.irfft(sfft.rfft(x, n=m, axis=0) * q.reshape(shape), n=m, axis=0)[:n]


def excitation(n: int, dt: float, band_hz: float, seed: int) -> np.ndarray:
    """Unit-RMS band-limited noise, tapered to rest at both ends, shape (n,)."""
    rng = np.random.default_rng([int(seed), EXCITATION_SALT])
    x = rng.standard_normal(n)
    band = min(float(band_hz), 0.45 / dt)
    x = signal.sosfiltfilt(signal.butter(4, band, fs=1.0 / dt, output="sos"), x)
    m = max(1, min(n // 10, 2000))
    w = np.ones(n)
    w[:m] = 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
    w[n - m:] = np.minimum(w[n - m:], w[:m][::-1])
    x = x * w
    return x / np.sqrt(np.mean(x ** 2))


def xcorr(a: np.ndarray, b: np.ndarray, neg: int, pos: int) -> np.ndarray:
    """``c[τ] = Σ_t b[t] a[t − τ]`` for ``τ = −neg … pos``; ``a`` (n,), ``b`` (n, k)."""
    m = sfft.next_fast_len(a.shape[0] + max(neg, pos) + 1, real=True)
    c = sfft.irfft(np.conj(sfft.rfft(a, n=m))[:, None] * sfft.rfft(b, n=m, axis=0), n=m,
                   axis=0)
    return np.concatenate([c[m - neg:], c[:pos + 1]]) if neg else c[:pos + 1]


def band_mean(x: np.ndarray, freqs: np.ndarray, ratio: float) -> np.ndarray:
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


def check_seeds(name: str, seeds: Sequence[int], n: int) -> tuple[int, ...]:
    """Return ``n`` or more non-negative integer seeds, none a test seed; raise otherwise."""
    out = tuple(int(check_int(f"{name}[{i}]", s, 0)) for i, s in enumerate(seeds))
    if len(out) < n:
        raise ValueError(f"{name} needs {n} seeds, got {len(out)}")
    bad = sorted(set(out) & set(TEST_SEEDS))
    if bad:
        raise ValueError(f"{name} contains the test noise seeds {bad}; ILC never learns on "
                         f"seeds {TEST_SEEDS.start}–{TEST_SEEDS.stop - 1} (docs/model.md §7)")
    return out[:n]

