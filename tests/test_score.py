"""The §7 score written once (:mod:`ztt_env.score`), against its definition in docs/model.md §7.

The definition: the mean over references and axes of the true-pose RMSE
divided by that of the paper's SMC-NDO on the same run. The tests compute
it with plain loops over made-up RMSEs and check each user of the module
(the tuner's per-run score, the scoreboard's cells) gives the same number.
"""

from __future__ import annotations

import numpy as np

from baselines.evaluate import Evaluation, aggregate, relative_scores
from ztt_env.score import cell_ratio, check_reference_runs, run_ratios, score


def _definition(rmse: np.ndarray, ref: np.ndarray) -> float:
    """Mean over references, runs and axes of rmse / ref, by loops (shape (refs, runs, 3))."""
    vals = [rmse[i, j, a] / ref[i, j, a] for i in range(rmse.shape[0])
            for j in range(rmse.shape[1]) for a in range(3)]
    return sum(vals) / len(vals)


def test_the_score_is_the_mean_of_the_cells_ratios_and_the_definition() -> None:
    rng = np.random.default_rng(3)
    rmse = rng.uniform(0.1, 2.0, (3, 5, 3))
    ref = rng.uniform(0.1, 2.0, (3, 5, 3))
    cells = np.array([cell_ratio(rmse[i], ref[i]) for i in range(3)])
    assert cells.shape == (3, 3)
    for i in range(3):
        for a in range(3):
            assert np.isclose(cells[i, a], np.mean([rmse[i, j, a] / ref[i, j, a]
                                                    for j in range(5)]), rtol=1e-14)
    want = _definition(rmse, ref)
    assert np.isclose(score(cells), want, rtol=1e-14)
    assert np.isclose(score(run_ratios(rmse, ref)), want, rtol=1e-14)


def test_the_tuners_per_run_score_aggregates_to_the_same_number() -> None:
    rng = np.random.default_rng(4)
    n_refs, n_plants = 2, 4
    rmse = rng.uniform(0.1, 2.0, (1, n_refs, n_plants, 3))
    ref = rng.uniform(0.1, 2.0, (1, n_refs, n_plants, 3))

    def ev(r: np.ndarray) -> Evaluation:
        shape = r.shape[:3]
        zeros = np.zeros(shape, dtype=np.int64)
        return Evaluation(rmse_true=r, rmse_measured=r, effort_rms=r, chattering=None,
                          saturation_count=zeros, probe_out_count=zeros,
                          diverged=np.zeros(shape, dtype=bool))

    per_run = relative_scores(ev(rmse), ev(ref))  # (1, refs, plants)
    per_plant = per_run.mean(axis=1)
    got = float(aggregate(per_plant)[0])
    assert np.isclose(got, _definition(rmse[0], ref[0]), rtol=1e-14)


def test_a_divergence_gives_a_non_finite_ratio_without_a_warning() -> None:
    with np.errstate(all="raise"):
        r = run_ratios(np.array([[np.inf, 1.0, 1.0]]), np.array([[1.0, 0.5, 2.0]]))
        assert np.isinf(r[0, 0]) and np.allclose(r[0, 1:], [2.0, 0.5])
        assert not np.isfinite(score(r))


def test_a_reference_run_that_diverged_cannot_normalise() -> None:
    check_reference_runs(np.ones((2, 3)), np.zeros(2, dtype=bool))
    for rm, div in ((np.ones((2, 3)), np.array([False, True])),
                    (np.zeros((2, 3)), np.zeros(2, dtype=bool))):
        try:
            check_reference_runs(rm, div)
        except ValueError as exc:
            assert "cannot normalise" in str(exc)
        else:
            raise AssertionError("no error")
