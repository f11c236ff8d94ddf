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
import pytest

DATA = Path(__file__).parent / "data"


def _maker():
    spec = importlib.util.spec_from_file_location("make_regression", DATA / "make_regression.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


def test_runs_match_the_stored_regression_data() -> None:
    stored = np.load(DATA / "regression.npz")
    now = _maker().runs()
    assert set(now) == set(stored.files)
    for key in stored.files:
        a, b = now[key], stored[key]
        assert a.shape == b.shape, key
        scale = float(np.max(np.abs(b))) or 1.0
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * scale, err_msg=key)


def test_regression_data_is_not_trivial() -> None:
    stored = np.load(DATA / "regression.npz")
    assert stored["smc_ndo_q_meas"].shape[1] == 3 and np.ptp(stored["smc_ndo_q_meas"]) > 1e-6
    assert np.all(stored["env_reward"] < 0)
    with pytest.raises(AssertionError):  # the comparison does see a one-LSB change
        np.testing.assert_allclose(stored["pid_q_meas"] + 50e-6 / 65536, stored["pid_q_meas"],
                                   rtol=1e-9, atol=1e-9 * float(np.max(np.abs(
                                       stored["pid_q_meas"]))))
