"""Running-metric accumulators of the compiled loop → tracking statistics (the one conversion).

The closed-loop kernel (:mod:`ztt_env.loop.loop_kernels`) sums, per run, the squared
measured and true errors, the squared effort, the maxima and the flag counts
over the metric window, in columns ``A_*`` of an ``(n_runs, N_ACC)`` array.
:func:`accumulated_metrics` turns those sums into RMSEs, maxima and counts;
:func:`ztt_env.loop.simulate`, :func:`ztt_env.loop.simulate_batch` and the env task
all read their statistics through it.
"""

from __future__ import annotations

import numpy as np

from ztt_env.loop import kernels as K

__all__ = ["ACC_FIELDS", "accumulated_metrics"]

#: Keys of :func:`accumulated_metrics`, in the order of :class:`ztt_env.loop.BatchResult`.
ACC_FIELDS: tuple[str, ...] = (
    "rmse_measured", "rmse_true", "max_error_measured", "max_error_true", "effort_rms",
    "effort_max", "saturation_count", "probe_out_count", "diverged", "n_samples",
)


def accumulated_metrics(acc: np.ndarray) -> dict[str, np.ndarray]:
    """Return the tracking statistics of runs from their accumulators.

    The RMSE of a run is ``sqrt(sum / n)`` with ``n`` its accumulated sample
    count (``A_N``); a run with no sample yet reports zeros. The kernel adds
    the squares in sample order, as :func:`ztt_env.metrics.rmse` does over a
    recorded array, so both give the same numbers bit for bit (tested).

    Parameters
    ----------
    acc : numpy.ndarray, shape (n_runs, N_ACC) or (N_ACC,)
        Accumulators (:mod:`ztt_env.loop.kernels` ``A_*`` columns).

    Returns
    -------
    dict of str to numpy.ndarray
        ``rmse_measured``, ``rmse_true``, ``max_error_measured``,
        ``max_error_true`` [m, rad], ``effort_rms``, ``effort_max`` [effort
        units], each shape (n_runs, 3) (or (3,)); ``saturation_count``,
        ``probe_out_count``, ``n_samples`` (int64) and ``diverged`` (bool),
        each shape (n_runs,) (or 0-d).

    Raises
    ------
    ValueError
        If the last axis is not ``N_ACC`` long.
    """
    a = np.asarray(acc, dtype=float)
    if a.ndim not in (1, 2) or a.shape[-1] != K.N_ACC:
        raise ValueError(f"acc has shape {a.shape}; expected (n_runs, {K.N_ACC}) or "
                         f"({K.N_ACC},)")
    cnt = np.maximum(a[..., K.A_N], 1.0)[..., None]

    def cols(start: int) -> np.ndarray:
        return a[..., start:start + 3].copy()

    return {
        "rmse_measured": np.sqrt(cols(K.A_SSE_MEAS) / cnt),
        "rmse_true": np.sqrt(cols(K.A_SSE_TRUE) / cnt),
        "max_error_measured": cols(K.A_MAX_MEAS),
        "max_error_true": cols(K.A_MAX_TRUE),
        "effort_rms": np.sqrt(cols(K.A_SSU) / cnt),
        "effort_max": cols(K.A_MAXU),
        "saturation_count": a[..., K.A_SAT].astype(np.int64),
        "probe_out_count": a[..., K.A_PROBE].astype(np.int64),
        "diverged": a[..., K.A_DIVERGED] != 0.0,
        "n_samples": a[..., K.A_N].astype(np.int64),
    }
