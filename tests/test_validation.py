"""The shared input checks (ztt_env.validation) and the accumulator conversion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ztt_env import validation as V


def test_check_number_converts_and_names_the_interval() -> None:
    assert V.check_number("dt", np.float32(1e-4), 0.0, lo_open=True) == pytest.approx(1e-4)
    assert isinstance(V.check_number("x", 3, 0.0), float)
    cases = [
        (dict(value=0.0, lo=0.0, lo_open=True), r"x=0\.0 must be a finite number > 0$"),
        (dict(value=-1, lo=0.0, unit="s"), r"x=-1 must be a finite number >= 0 \[s\]$"),
        (dict(value=2.0, lo=0.0, hi=1.0, hi_open=True),
         r"x=2\.0 must be a finite number in \[0, 1\)$"),
        (dict(value=math.nan), r"x=nan must be a finite number$"),
        (dict(value="1.0"), r"x='1\.0' must be a finite number$"),
        (dict(value=True), r"x=True must be a finite number$"),
        (dict(value=[1.0, 2.0]), r"x=\[1\.0, 2\.0\] must be a finite number$"),
    ]
    for kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            V.check_number("x", **kwargs)


def test_check_range_on_arrays() -> None:
    out = V.check_range("zeta", (0.1, 0.2, 0.3), 0.0, 1.0, lo_open=True, hi_open=True)
    np.testing.assert_array_equal(out, [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"zeta=\(0\.1, 1\.5\) must be finite and in \(0, 1\)"):
        V.check_range("zeta", (0.1, 1.5), 0.0, 1.0, lo_open=True, hi_open=True)
    with pytest.raises(ValueError, match=r"c=\[1\.0, inf\] must be finite$"):
        V.check_range("c", np.array([1.0, np.inf]))


def test_check_int_index_and_choice() -> None:
    assert V.check_int("n", np.int64(3), 1) == 3
    for bad in (0, 2.0, True, "3"):
        with pytest.raises(ValueError, match=r"n=.* must be an integer >= 1$"):
            V.check_int("n", bad, 1)
    with pytest.raises(ValueError, match=r"bits=40 must be an integer in \[1, 32\]"):
        V.check_int("bits", 40, 1, 32)
    assert V.check_index("start", 9, 10) == 9
    with pytest.raises(ValueError, match=r"start=10 is out of range; allowed \[0, 9\]"):
        V.check_index("start", 10, 10)
    assert V.check_choice("shape", "star", ("star", "logo")) == "star"
    with pytest.raises(ValueError, match=r"unknown shape 'stra'; allowed: star, logo$"):
        V.check_choice("shape", "stra", ("star", "logo"))
    V.check_keys({"a": 1}, ["a", "b"], "option(s)")
    msg = r"unknown option\(s\) \['c'\] here; allowed: \['a', 'b'\]"
    with pytest.raises(ValueError, match=msg):
        V.check_keys({"a": 1, "c": 2}, ["b", "a"], "option(s)", " here")


def test_check_vector_and_per_axis() -> None:
    v = V.check_vector("amp", [1.0, 2.0, 3.0], positive=True)
    assert v.dtype == np.float64 and v.shape == (3,)
    msg = r"amp=\[1\.0, 2\.0\] must have shape \(3,\), got shape \(2,\)"
    with pytest.raises(ValueError, match=msg):
        V.check_vector("amp", [1.0, 2.0])
    msg = r"amp=\[1\.0, 0\.0, 1\.0\] must be finite and > 0 on every"
    with pytest.raises(ValueError, match=msg):
        V.check_vector("amp", [1.0, 0.0, 1.0], positive=True)
    assert V.check_per_axis("kp", 2) == (2.0, 2.0, 2.0)
    assert V.check_per_axis("kd", (0, 1, 2), strictly_positive=False) == (0.0, 1.0, 2.0)
    with pytest.raises(ValueError, match=r"kd=-1 must be finite and >= 0"):
        V.check_per_axis("kd", -1, strictly_positive=False)
    with pytest.raises(ValueError, match=r"kp=\(1, 2\) must be a float or 3 per-axis floats"):
        V.check_per_axis("kp", (1, 2))
    with pytest.raises(ValueError, match=r"kp='x' must be a float or 3 per-axis floats"):
        V.check_per_axis("kp", "x")


def test_accumulated_metrics_from_sums_written_by_hand() -> None:
    """Fill the accumulator columns from known per-sample errors and check the conversion
    against numpy over the same samples."""
    from ztt_env.loop import kernels as K
    from ztt_env.loop.accumulators import ACC_FIELDS, accumulated_metrics

    rng = np.random.default_rng(0)
    n = 50
    em, et, u = (rng.normal(size=(2, n, 3)) for _ in range(3))
    acc = np.zeros((2, K.N_ACC))
    acc[:, K.A_SSE_MEAS:K.A_SSE_MEAS + 3] = (em**2).sum(1)
    acc[:, K.A_SSE_TRUE:K.A_SSE_TRUE + 3] = (et**2).sum(1)
    acc[:, K.A_MAX_MEAS:K.A_MAX_MEAS + 3] = np.abs(em).max(1)
    acc[:, K.A_MAX_TRUE:K.A_MAX_TRUE + 3] = np.abs(et).max(1)
    acc[:, K.A_SSU:K.A_SSU + 3] = (u**2).sum(1)
    acc[:, K.A_MAXU:K.A_MAXU + 3] = np.abs(u).max(1)
    acc[:, K.A_N] = n
    acc[:, K.A_SAT] = [3, 0]
    acc[:, K.A_PROBE] = [0, 7]
    acc[1, K.A_DIVERGED] = 1.0
    m = accumulated_metrics(acc)
    assert tuple(m) == ACC_FIELDS
    np.testing.assert_allclose(m["rmse_measured"], np.sqrt((em**2).mean(1)), rtol=1e-14)
    np.testing.assert_allclose(m["rmse_true"], np.sqrt((et**2).mean(1)), rtol=1e-14)
    np.testing.assert_allclose(m["effort_rms"], np.sqrt((u**2).mean(1)), rtol=1e-14)
    np.testing.assert_array_equal(m["max_error_true"], np.abs(et).max(1))
    assert m["saturation_count"].tolist() == [3, 0] and m["probe_out_count"].tolist() == [0, 7]
    assert m["diverged"].tolist() == [False, True] and m["n_samples"].tolist() == [n, n]
    one = accumulated_metrics(acc[0])  # one run: (3,) arrays and 0-d counts
    assert one["rmse_true"].shape == (3,) and int(one["saturation_count"]) == 3
    empty = accumulated_metrics(np.zeros(K.N_ACC))  # no sample yet: zeros, not nan
    assert np.all(empty["rmse_true"] == 0.0)
    with pytest.raises(ValueError, match=r"acc has shape \(2, 5\)"):
        accumulated_metrics(np.zeros((2, 5)))
