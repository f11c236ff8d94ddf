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

The package's modules, by job: :mod:`~baselines.ilc.design` (the design and
its defaults), :mod:`~baselines.ilc.signals` (Q-filter, offset reference,
excitation), :mod:`~baselines.ilc.runs` (closed-loop runs with a
feed-forward), :mod:`~baselines.ilc.identification`,
:mod:`~baselines.ilc.learning_filter`, :mod:`~baselines.ilc.trials` (one
plant) and :mod:`~baselines.ilc.batches` (many plants).
"""

from baselines.ilc.batches import ILCBatchResult, learn_and_evaluate, learning_runs
from baselines.ilc.design import (
    IDENTIFICATION_SEED_BASE,
    PATHS,
    TEST_SEEDS,
    TRIAL_SEED_BASE,
    ILCDesign,
)
from baselines.ilc.identification import (
    ClosedLoopModel,
    identification_runs,
    identify_closed_loop,
    identify_closed_loops,
)
from baselines.ilc.learning_filter import LearningFilter, learning_filter
from baselines.ilc.signals import offset_reference, q_filter, q_response
from baselines.ilc.trials import ILCEvaluation, ILCResult, evaluate_ilc, learn_ilc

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
    "identify_closed_loops",
    "learning_filter",
    "learn_ilc",
    "evaluate_ilc",
    "learning_runs",
    "learn_and_evaluate",
]
