"""The loop for a plan (:mod:`tuning.plan_loop`): its space, its gates and its score."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import make_controller
from baselines.gains_file import read_gains_file
from tuning.objective import BANDS
from tuning.plan_loop import (
    PER_AXIS,
    SPAN_ABOVE,
    SPAN_BELOW,
    PlanObjective,
    controller_of,
    plan_space,
)


@pytest.fixture(scope="module")
def tuned():
    return read_gains_file("default")[1]


def test_the_space_spans_the_tuned_gains_per_axis(tuned) -> None:
    space = plan_space(tuned)
    assert len(space) == 6 * 3
    assert sorted(space) == sorted(PER_AXIS.param_names())  # the tuner's per-axis names
    for key, d in space.items():
        v = PER_AXIS.params_from_gains(tuned)[key]
        assert d.log and d.low == pytest.approx(v / SPAN_BELOW) and d.high == pytest.approx(
            v * SPAN_ABOVE)


def test_a_loop_that_faults_without_a_plan_learns_nothing(tuned) -> None:
    obj = PlanObjective(make_controller("smc_ndo", tuned), n_curves=1, n_plants=1)
    wild = dict(PER_AXIS.params_from_gains(tuned))
    wild.update({k: v * 1e4 for k, v in wild.items() if k.startswith("a1")})  # saturates
    out = obj(controller_of(wild), progress=lambda *_: pytest.fail("a plan was learned"))
    assert not out.feasible and out.reason.startswith("without a plan")
    assert out.score == np.inf


def test_with_a_plan_the_tuned_loop_keeps_only_the_noise(tuned) -> None:
    """On a fastest-band curve the base's error is mostly the repeating tracking error,
    which the plan's learning removes (ILC's convergence): the ratio to the base alone
    falls well below 1 on every axis."""
    base = make_controller("smc_ndo", tuned)
    fast50 = [b for b in BANDS if b.name == "fast50"]
    out = PlanObjective(base, n_curves=1, n_plants=1, bands=fast50)(base)
    assert out.feasible
    assert out.band_axis.max() < 0.5
