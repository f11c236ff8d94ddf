"""The motion content of a reference, from its definition alone (no controller, no run).

Per axis: where the energy of the reference velocity lies in frequency (the
median and the 95 % frequency of its spectrum), and the peak velocity and
acceleration, over the path proper (from :attr:`Reference.metric_start`).
This is what the training and validation bands of docs/model.md §7 are
compared with (:func:`ztt_env.protocol.band_coverage`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ztt_env.references.container import Reference

__all__ = ["Content", "reference_content", "velocity_frequency"]


def velocity_frequency(vel: np.ndarray, dt: float, fraction: float) -> np.ndarray:
    """Frequency below which ``fraction`` of each axis's velocity energy lies [Hz].

    Parameters
    ----------
    vel : numpy.ndarray, shape (n, 3)
        Velocity samples [m/s, rad/s, rad/s].
    dt : float
        Sample period [s].
    fraction : float
        In (0, 1], e.g. 0.5 (median frequency) or 0.95.

    Returns
    -------
    numpy.ndarray, shape (3,)
        From the periodogram ``|rfft(v)|²`` on the grid ``k / (n dt)``, DC
        included: 0 for an axis that moves at constant speed (a ramp) or not
        at all.
    """
    v = np.asarray(vel, dtype=float)
    f = np.fft.rfftfreq(len(v), dt)
    p = np.abs(np.fft.rfft(v, axis=0)) ** 2  # (n_freq, 3)
    total = p.sum(axis=0)
    c = np.cumsum(p, axis=0) / np.where(total > 0.0, total, 1.0)
    out = np.zeros(3)
    for ax in range(3):
        if total[ax] > 0.0:
            out[ax] = f[min(int(np.searchsorted(c[:, ax], fraction)), len(f) - 1)]
    return out


@dataclass(frozen=True)
class Content:
    """Motion content of a reference per axis (Z, θx, θy), over its path proper.

    Attributes
    ----------
    f50, f95 : numpy.ndarray, shape (3,)
        Median and 95 % frequency of the velocity's energy [Hz]
        (:func:`velocity_frequency`); 0 for a constant-speed ramp.
    peak_velocity : numpy.ndarray, shape (3,)
        Largest |velocity| [m/s, rad/s, rad/s].
    peak_acceleration : numpy.ndarray, shape (3,)
        Largest |acceleration| [m/s², rad/s², rad/s²].
    """

    f50: np.ndarray
    f95: np.ndarray
    peak_velocity: np.ndarray
    peak_acceleration: np.ndarray


def reference_content(ref: Reference) -> Content:
    """Return the motion content of ``ref`` over its path proper.

    Parameters
    ----------
    ref : Reference

    Returns
    -------
    Content
    """
    vel = ref.vel[ref.metric_start:]
    acc = ref.acc[ref.metric_start:]
    return Content(f50=velocity_frequency(vel, ref.dt, 0.5),
                   f95=velocity_frequency(vel, ref.dt, 0.95),
                   peak_velocity=np.abs(vel).max(axis=0),
                   peak_acceleration=np.abs(acc).max(axis=0))
