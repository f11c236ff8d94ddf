"""The weighted, damped least-squares step of the agents' fits, and their objective.

Both fits of a linear residual (:mod:`agents.linear.fit`, in the compiled
loop, and :mod:`agents.rl.feedforward`, through the env, for an SB3 actor)
minimise the true-pose error over training curves, each curve and axis
weighted by ``1 / mean(e_base²)`` (its error relative to the base's), by
Gauss-Newton steps: perturb each weight by a finite difference, solve the
damped least-squares problem for the step, and keep the best fraction of it
that lowers the objective.

The objective is the fits' loss, not the score: per axis, the root of the
mean over curves of each curve's mean squared error over the base's
(:func:`error_ratio`), a sum of squares that Gauss-Newton can minimise. The
score of docs/model.md §7 (:mod:`ztt_env.score`: the mean over runs and
axes of the RMSE ratios) is what validation (:mod:`agents.validation`)
computes and what chooses between fits.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from ztt_env.metrics import ZERO_GUARD

__all__ = ["LOOKAHEAD_STEP", "FEEDBACK_STEP", "LM_DAMPING", "LINE_SEARCH", "DIAGONAL_FLOOR",
           "relative_weights", "error_ratio", "damped_step", "Normal", "Trial",
           "gauss_newton_step"]

#: Finite-difference step of a lookahead weight: a pre-squash change of this RMS.
LOOKAHEAD_STEP = 0.3
#: Finite-difference step of a fed-back weight (error, velocity, effort, NDO estimate),
#: whose loop is far more sensitive.
FEEDBACK_STEP = 0.03
#: Levenberg-Marquardt damping: this fraction of each normal-matrix diagonal entry.
LM_DAMPING = 1e-3
#: Fractions of the Gauss-Newton step the line search tries (the best one is kept).
LINE_SEARCH = (1.0, 0.5, 0.25, 0.125)
#: With damping, every diagonal entry also gets this fraction of the largest one, so that
#: a column that is always 0 leaves the system solvable (its weight stays 0).
DIAGONAL_FLOOR = 1e-12


def relative_weights(base_errors: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Return, per curve, the weight of each axis's squared error in the objective.

    Parameters
    ----------
    base_errors : sequence of numpy.ndarray, each shape (n_i, 3)
        The base controller's error on each curve [SI].

    Returns
    -------
    list of numpy.ndarray, each shape (3,)
        ``1 / mean(e_base²) / n_i``: a sum of ``w · e²`` over a curve's samples
        is its mean square error relative to the base's.
    """
    return [1.0 / np.maximum(np.mean(e * e, axis=0), ZERO_GUARD) / len(e) for e in base_errors]


def error_ratio(errors: Sequence[np.ndarray], weights: Sequence[np.ndarray]) -> np.ndarray:
    """Return the fits' loss per axis: ``sqrt(mean over curves of mean(e²) / mean(e_base²))``.

    Not the §7 score (:func:`ztt_env.score.score`, a mean of RMSE ratios): a
    root of pooled squared ratios, whose square is the least-squares sum the
    Gauss-Newton step lowers.

    Parameters
    ----------
    errors : sequence of numpy.ndarray, each shape (n_i, 3)
        The error on each curve [SI].
    weights : sequence of numpy.ndarray, each shape (3,)
        From :func:`relative_weights`.

    Returns
    -------
    numpy.ndarray, shape (3,)
        1.0: the base's error; inf where a run diverged.
    """
    return np.sqrt(np.mean([np.sum(e * e * w, axis=0) for e, w in
                            zip(errors, weights, strict=True)], axis=0))


def damped_step(errors: Sequence[np.ndarray], columns: Sequence[Sequence[np.ndarray]],
                weights: Sequence[np.ndarray], *, ridge: float = 0.0,
                damping: float = 0.0) -> np.ndarray:
    """Return the step ``x`` minimising ``Σ_curves Σ w |e + Σ_j x_j Δe_j|²`` (ridge or damped).

    Parameters
    ----------
    errors : sequence of numpy.ndarray, each shape (n_i, 3)
        The error on each curve at the current weights.
    columns : sequence of sequences of numpy.ndarray
        Per curve, the error's response ``Δe_j`` (shape (n_i, 3)) to each parameter.
    weights : sequence of numpy.ndarray, each shape (3,)
        From :func:`relative_weights`.
    ridge : float
        Adds this fraction of the normal matrix's mean diagonal to every diagonal entry.
    damping : float
        Adds this fraction of each diagonal entry to itself (Levenberg-Marquardt, for
        columns of very different sizes), and :data:`DIAGONAL_FLOOR` of the largest.

    Returns
    -------
    numpy.ndarray, shape (n_parameters,)
        Zeros if every curve's run diverged (no linear information).
    """
    n_par = len(columns[0])
    normal = Normal(n_par)
    for e, cols, w in zip(errors, columns, weights, strict=True):
        normal.add(e, cols, w)
    return normal.solve(ridge=ridge, damping=damping)


class Normal:
    """The normal equations of :func:`damped_step`, summed one curve at a time.

    A fit that runs its curves one by one adds each curve's columns here and
    drops them, so its memory holds one curve's responses, not every curve's.

    Parameters
    ----------
    n_par : int
        Number of parameters (columns).
    """

    def __init__(self, n_par: int) -> None:
        self.n_par = n_par
        self.ata = np.zeros((n_par, n_par))
        self.atb = np.zeros(n_par)
        self.used = 0

    def add(self, e: np.ndarray, cols: Sequence[np.ndarray], w: np.ndarray) -> None:
        """Add one curve: its error ``e`` (n, 3), responses ``cols`` (each (n, 3)), weights."""
        if not (np.all(np.isfinite(e)) and all(np.all(np.isfinite(c)) for c in cols)):
            return  # a run diverged: no linear information on this curve
        self.used += 1
        a = np.stack([c * np.sqrt(w) for c in cols], axis=-1).reshape(-1, self.n_par)
        b = (e * np.sqrt(w)).reshape(-1)
        self.ata += a.T @ a
        self.atb += a.T @ b

    def solve(self, *, ridge: float = 0.0, damping: float = 0.0) -> np.ndarray:
        """Return the step (see :func:`damped_step`); zeros if no curve was usable."""
        n_par, ata = self.n_par, self.ata
        if self.used == 0:
            return np.zeros(n_par)
        reg = ridge * max(float(np.trace(ata)) / n_par, ZERO_GUARD) * np.eye(n_par)
        if damping > 0.0:
            diag = np.diag(ata).copy()
            reg += damping * np.diag(diag) + DIAGONAL_FLOOR * max(
                float(diag.max(initial=0.0)), ZERO_GUARD) * np.eye(n_par)
        return np.linalg.solve(ata + reg, -self.atb)


class Trial(NamedTuple):
    """The best fraction of a Gauss-Newton step (:func:`gauss_newton_step`)."""

    #: Index into :data:`LINE_SEARCH` of the fraction kept.
    index: int
    #: The parameters after the fraction of the step.
    theta: np.ndarray
    #: The error on each curve with them.
    errors: list[np.ndarray]
    #: Their :func:`error_ratio`.
    ratio: np.ndarray

    @property
    def fraction(self) -> float:
        """The fraction of the step kept."""
        return LINE_SEARCH[self.index]


def gauss_newton_step(errors_of: Callable[[list[np.ndarray]], list[list[np.ndarray]]],
                      theta: np.ndarray, delta: np.ndarray, live: np.ndarray,
                      errors: list[np.ndarray], weights: Sequence[np.ndarray], *,
                      curve_by_curve: Callable[..., None] | None = None) -> Trial:
    """Take one damped Gauss-Newton step from ``theta``, with a line search over its fractions.

    Parameters
    ----------
    errors_of : callable
        Runs every curve once per parameter vector given; returns, per vector,
        the error on each curve (the line search's call is the last one).
    theta : numpy.ndarray, shape (n_parameters,)
        The parameters now.
    delta : numpy.ndarray, shape (n_parameters,)
        The finite difference of each parameter.
    live : numpy.ndarray of int
        The parameters that move (the others keep their value).
    errors : list of numpy.ndarray
        The error on each curve at ``theta``.
    weights : sequence of numpy.ndarray
        From :func:`relative_weights`.
    curve_by_curve : callable, optional
        ``curve_by_curve(thetas, take)`` runs every curve once per parameter
        vector and calls ``take(i, errors_i)`` after curve ``i`` (``errors_i``
        the error of each vector on it): the finite differences are then
        summed one curve at a time (:class:`Normal`), the same sums in the
        same order, holding one curve's responses at a time. None: through
        ``errors_of``, every curve's at once.

    Returns
    -------
    Trial
        The fraction of :data:`LINE_SEARCH` with the lowest objective (the
        caller keeps it only if it is lower than at ``theta``).
    """
    n_par = len(theta)
    probes = [theta + delta[j] * np.eye(n_par)[j] for j in live]
    step = np.zeros(n_par)
    if curve_by_curve is not None:
        normal = Normal(len(live))

        def take(i: int, resp: list[np.ndarray]) -> None:
            normal.add(errors[i], [(resp[c] - errors[i]) / delta[j]
                                   for c, j in enumerate(live)], weights[i])

        curve_by_curve(probes, take)
        step[live] = normal.solve(damping=LM_DAMPING)
    else:
        responses = errors_of(probes)
        columns = [[(responses[c][i] - errors[i]) / delta[j] for c, j in enumerate(live)]
                   for i in range(len(errors))]
        step[live] = damped_step(errors, columns, weights, damping=LM_DAMPING)
    thetas = [theta + f * step for f in LINE_SEARCH]
    trials = errors_of(thetas)
    scores = [error_ratio(t, weights) for t in trials]
    k = int(np.argmin([np.mean(r * r) for r in scores]))
    return Trial(k, thetas[k], trials[k], scores[k])
