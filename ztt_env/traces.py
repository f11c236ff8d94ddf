"""Traces kept for figures: a run's samples thinned to at most about :data:`MAX_TRACE`."""

from __future__ import annotations

__all__ = ["MAX_TRACE", "decimate"]

#: Longest trace kept per run for the figures [samples].
MAX_TRACE = 4000


def decimate(n: int, max_points: int = MAX_TRACE) -> slice:
    """Return a slice that keeps every ``k``-th of ``n`` samples, at most about ``max_points``.

    Parameters
    ----------
    n : int
        Samples of the trace, >= 0.
    max_points : int, optional
        Samples to keep at the most (about; ``k = max(1, n // max_points)``),
        >= 1; default :data:`MAX_TRACE`.

    Returns
    -------
    slice
        ``slice(0, n, k)``.
    """
    return slice(0, n, max(1, n // max_points))
