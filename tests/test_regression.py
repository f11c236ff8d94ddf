"""Stored runs (``tests/data/regression.npz``) against the current code.

A change that alters the simulated numbers fails here, however it came about
(a refactor, a kernel change, a stale compile cache). If the change is meant,
regenerate the file with ``python tests/data/make_regression.py`` and say why.
The tolerance leaves room only for last-digit differences of libm across
platforms, amplified by a stable closed loop.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

DATA = Path(__file__).parent / "data"


def _maker():
    spec = importlib.util.spec_from_file_location("make_regression", DATA / "make_regression.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


def _matches(a: np.ndarray, b: np.ndarray) -> bool:
    """The regression comparison: equal but for last-digit libm differences."""
    scale = float(np.max(np.abs(b))) or 1.0
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=1e-9, atol=1e-9 * scale))


def test_runs_match_the_stored_regression_data() -> None:
    stored = np.load(DATA / "regression.npz")
    now = _maker().runs()
    assert set(now) == set(stored.files)
    for key in stored.files:
        assert _matches(now[key], stored[key]), key


def test_regression_data_is_not_trivial() -> None:
    stored = np.load(DATA / "regression.npz")
    assert stored["smc_ndo_q_meas"].shape[1] == 3 and np.ptp(stored["smc_ndo_q_meas"]) > 1e-6
    assert np.all(stored["env_reward"] < 0)


def test_the_comparison_sees_a_sub_lsb_change_of_the_plant() -> None:
    """Rerun the stored PID case with the probes' rest gap moved by half an ADC step (the
    readings then round the other way now and then), or with another noise seed: the
    comparison must fail on both (it does see real changes)."""
    from baselines import make_controller, simulate
    from ztt_env import StageParams
    from ztt_env.references import make_reference

    maker = _maker()
    ref = make_reference("star", duration=0.2, lead_in=0.1, dwell=0.05)
    p = StageParams()
    base = simulate(ref, make_controller("pid"), p, seed=0).q_meas[::maker.EVERY]
    assert _matches(base, np.load(DATA / "regression.npz")["pid_q_meas"])
    for params, seed in ((p.replace(gap0=p.gap0 + 0.5 * p.adc_lsb), 0), (p, 1)):
        moved = simulate(ref, make_controller("pid"), params, seed=seed).q_meas[::maker.EVERY]
        assert not _matches(moved, base), (params.gap0, seed)
