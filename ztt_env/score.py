"""The score of docs/model.md §7, written once: ratios of true-pose RMSEs on the same runs.

The score of a controller on a set is the mean over references and axes of
its true-pose RMSE divided by that of SMC-NDO with the paper's gains on the
same run (same reference, plant and noise seed; 1.0 = the paper's SMC-NDO;
lower is better). Its parts, each computed here only:

- :func:`run_ratios`: per run and axis, the RMSE over the reference
  controller's on that run;
- :func:`cell_ratio`: per axis, the mean over a cell's runs (its plants and
  noise seeds) of the per-run ratio;
- :func:`score`: the mean over every run (every reference, plant, noise
  seed) and axis of the per-run ratio; with the same number of runs per
  reference it is the mean over references and axes of the cells' ratios.

The functions know arrays of RMSEs, not controllers: the batched
evaluator's per-run scores (``baselines.evaluate.relative_scores``), the
agents' validation (whose reference run is the agent's own base
controller) and the scoreboard pass the two runs' RMSEs. (The tuner's
objective, ``tuning.objective``, still divides the RMSEs itself, with the
same arithmetic, before it clips a diverged run's ratio.)

A fit's loss is not the score: the least-squares fits of
``agents.least_squares`` minimise a root of pooled mean squared errors, a
smooth function of the weights, and report it as their loss.
"""

from __future__ import annotations

import numpy as np

__all__ = ["run_ratios", "cell_ratio", "score", "check_reference_runs"]


def run_ratios(rmse_true: np.ndarray, reference_rmse_true: np.ndarray) -> np.ndarray:
    """Per run and axis: true-pose RMSE over the reference controller's on the same run.

    Parameters
    ----------
    rmse_true : array_like, shape (..., 3)
        The entry's true-pose RMSE per run and axis [m, rad].
    reference_rmse_true : array_like, broadcastable to ``rmse_true``
        The reference controller's (the paper's SMC-NDO for the §7 score) on
        the same runs [m, rad].

    Returns
    -------
    numpy.ndarray, shape of the broadcast
        ``inf`` where a run diverged (RMSE ``inf``), NaN where both are
        non-finite; no floating-point warning is raised.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(rmse_true, dtype=float) / np.asarray(reference_rmse_true, dtype=float)


def cell_ratio(rmse_true: np.ndarray, reference_rmse_true: np.ndarray) -> np.ndarray:
    """Per axis, the mean over a cell's runs of :func:`run_ratios`.

    Parameters
    ----------
    rmse_true, reference_rmse_true : array_like, shape (n_runs, 3)
        A cell's runs (its plants and noise seeds) [m, rad].

    Returns
    -------
    numpy.ndarray, shape (3,)
        Non-finite where any run diverged.
    """
    with np.errstate(invalid="ignore"):
        return np.mean(run_ratios(rmse_true, reference_rmse_true), axis=0)


def score(ratios: np.ndarray) -> float:
    """Return the mean over runs (or cells) and axes of per-axis ratios.

    Parameters
    ----------
    ratios : array_like, shape (..., 3)
        Per-run ratios (:func:`run_ratios`) or the cells' ratios
        (:func:`cell_ratio`) of cells with equal run counts.

    Returns
    -------
    float
        Non-finite where a ratio is.
    """
    with np.errstate(invalid="ignore"):
        return float(np.mean(np.asarray(ratios, dtype=float)))


def check_reference_runs(reference_rmse_true: np.ndarray, diverged: np.ndarray) -> None:
    """Raise if the reference runs cannot normalise a score (a divergence, a zero RMSE).

    Parameters
    ----------
    reference_rmse_true : array_like
        The reference controller's true-pose RMSEs [m, rad].
    diverged : array_like of bool
        Its runs that diverged.

    Raises
    ------
    ValueError
        If a reference run diverged or an RMSE is not > 0.
    """
    if np.any(diverged) or not np.all(np.asarray(reference_rmse_true) > 0):
        raise ValueError("the paper-gain baseline diverged or has a zero RMSE on this set; "
                         "it cannot normalise the score")
