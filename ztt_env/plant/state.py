"""Explicit, batched plant state: a named tuple of arrays.

A single plant is the batch of one. Every array's first axis is the plant
index; the compiled kernels update the arrays in place.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["PlantState", "empty_state"]


class PlantState(NamedTuple):
    """State of ``n_envs`` plants (SI units).

    Attributes
    ----------
    x : numpy.ndarray, shape (n_envs, 3)
        True pose (Z [m], θx [rad], θy [rad]).
    xdot : numpy.ndarray, shape (n_envs, 3)
        True pose rate [m/s, rad/s].
    v : numpy.ndarray, shape (n_envs, 3)
        Amplifier output voltage of the last step, per actuator [V].
    v_lag : numpy.ndarray, shape (n_envs, 3)
        State of the optional amplifier lag [V].
    h : numpy.ndarray, shape (n_envs, 3)
        Bouc–Wen hysteresis variable per actuator [V].
    q_meas : numpy.ndarray, shape (n_envs, 3)
        Measured (noisy, quantised) pose at the current sample [m, rad].
    vel : numpy.ndarray, shape (n_envs, 3)
        Velocity estimate of the measured pose [m/s, rad/s].
    rng : numpy.ndarray of uint64, shape (n_envs,)
        Per-plant generator state (sensor noise).
    """

    x: np.ndarray
    xdot: np.ndarray
    v: np.ndarray
    v_lag: np.ndarray
    h: np.ndarray
    q_meas: np.ndarray
    vel: np.ndarray
    rng: np.ndarray

    @property
    def n_envs(self) -> int:
        """Number of plants in the batch."""
        return int(self.x.shape[0])

    def copy(self) -> PlantState:
        """Return a deep copy (independent arrays)."""
        return PlantState(*(a.copy() for a in self))

    def take(self, idx: int | np.ndarray) -> PlantState:
        """Return the sub-batch ``idx`` as a new state (copies)."""
        sel = np.atleast_1d(np.asarray(idx))
        return PlantState(*(a[sel].copy() for a in self))


def empty_state(n_envs: int) -> PlantState:
    """Allocate (zeroed) state arrays for ``n_envs`` plants."""
    if int(n_envs) < 1:
        raise ValueError(f"n_envs={n_envs!r} must be >= 1")
    n = int(n_envs)
    z = [np.zeros((n, 3)) for _ in range(7)]
    return PlantState(*z, np.zeros(n, dtype=np.uint64))
