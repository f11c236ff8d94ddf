"""How well a twin fits: fit percentages, residual tests and the warnings they raise.

- **Fit per axis** in percent, as MATLAB's ``compare`` reports it: ``100 (1 - ‖y - ŷ‖ /
  ‖y - ȳ‖)`` (normalised RMSE fit), on the fitting data and on the validation segment,
  which the fit never saw.
- **Whiteness** of each probe's residual (MATLAB's ``resid``): its normalised
  autocorrelation at lags 1 … :data:`LAGS`, times ``√N``, is standard normal at each lag
  when the model is right; the test fails when the largest exceeds the two-sided bound of
  :data:`RISK` with a Bonferroni correction over the lags and probes.
- **Independence from the input**: the cross-correlation of each residual with each
  actuator's voltage at lags 0 … :data:`LAGS`, the same way (a residual that still
  carries the input means dynamics the model lacks).

A twin that fails any test, fits the validation segment worse than :data:`MIN_FIT_PCT`,
leaves more than :data:`MAX_EXCESS` times the sensor noise unexplained or ends a
parameter on a bound is reported with a warning (:func:`warnings`), never silently.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from ztt_env.paper import AXES

__all__ = ["fit_percent", "CorrelationTest", "whiteness", "cross_correlation", "warnings",
           "LAGS", "RISK", "MIN_FIT_PCT", "MAX_EXCESS"]

#: Lags of the residual tests [samples].
LAGS = 25
#: Risk of a false alarm of each test (all lags and channels together).
RISK = 0.01
#: Validation fit below which a twin is flagged [%].
MIN_FIT_PCT = 97.0
#: Residual RMS over the sensor noise's (ADC included) above which a twin is flagged.
MAX_EXCESS = 1.1


def fit_percent(data: np.ndarray, model: np.ndarray) -> dict[str, float]:
    """Return the normalised RMSE fit [%] per axis of ``model`` against ``data`` (n, 3)."""
    err = np.linalg.norm(data - model, axis=0)
    spread = np.linalg.norm(data - data.mean(axis=0), axis=0)
    return {ax: float(100.0 * (1.0 - err[i] / spread[i])) if spread[i] > 0 else float("nan")
            for i, ax in enumerate(AXES)}


@dataclass(frozen=True)
class CorrelationTest:
    """A residual test: the largest normalised correlation against its bound.

    Attributes
    ----------
    peak : numpy.ndarray
        Largest ``|r(τ)| √N`` over the lags, per channel (shape (3,) or (3, 3)).
    bound : float
        The bound at :data:`RISK` with the Bonferroni correction.
    passed : bool
        Every channel at or below the bound.
    """

    peak: np.ndarray
    bound: float
    passed: bool

    def to_dict(self) -> dict:
        """Return the test as JSON-ready values."""
        return {"peak": np.round(self.peak, 3).tolist(), "bound": round(self.bound, 3),
                "passed": bool(self.passed), "lags": LAGS, "risk": RISK}


def _bound(n_tests: int) -> float:
    return float(NormalDist().inv_cdf(1.0 - RISK / (2.0 * n_tests)))


def _corr(a: np.ndarray, b: np.ndarray, lags: range) -> np.ndarray:
    """Normalised correlation of ``a[k + τ]`` with ``b[k]`` times ``√N``, per lag."""
    a = a - a.mean()
    b = b - b.mean()
    n = len(a)
    scale = np.sqrt((a @ a) * (b @ b)) / np.sqrt(n)
    return np.array([(a[tau:] @ b[:n - tau]) / scale for tau in lags])


def whiteness(residual: np.ndarray) -> CorrelationTest:
    """Test residuals (n, 3) for whiteness at lags 1 … :data:`LAGS` (see the module)."""
    peak = np.array([np.abs(_corr(residual[:, j], residual[:, j], range(1, LAGS + 1))).max()
                     for j in range(residual.shape[1])])
    bound = _bound(LAGS * residual.shape[1])
    return CorrelationTest(peak=peak, bound=bound, passed=bool((peak <= bound).all()))


def cross_correlation(residual: np.ndarray, inputs: np.ndarray) -> CorrelationTest:
    """Test residuals (n, 3) for correlation with inputs (n, 3) at lags 0 … :data:`LAGS`."""
    peak = np.array([[np.abs(_corr(residual[:, j], inputs[:, a], range(LAGS + 1))).max()
                      for a in range(inputs.shape[1])] for j in range(residual.shape[1])])
    bound = _bound((LAGS + 1) * peak.size)
    return CorrelationTest(peak=peak, bound=bound, passed=bool((peak <= bound).all()))


def warnings(fit_validation: dict[str, float], white: CorrelationTest,
             xcorr: CorrelationTest, excess: float, at_bound: list[str]) -> list[str]:
    """Return one line per reason to distrust a twin (empty: nothing found).

    Parameters
    ----------
    fit_validation : dict
        Validation fit per axis [%].
    white, xcorr : CorrelationTest
        The residual tests.
    excess : float
        Residual RMS over the sensor noise's.
    at_bound : list of str
        Parameters that ended on a bound of the fit.
    """
    out = []
    low = {ax: v for ax, v in fit_validation.items() if not v >= MIN_FIT_PCT}
    if low:
        out.append("validation fit below " f"{MIN_FIT_PCT:g} %: " + ", ".join(
            f"{ax} {v:.2f} %" for ax, v in low.items()))
    if not white.passed:
        out.append(f"residuals not white: largest autocorrelation {white.peak.max():.1f} "
                   f"against the bound {white.bound:.1f} (dynamics the model lacks, or a "
                   "stage outside the model family)")
    if not xcorr.passed:
        out.append(f"residuals correlated with the input: {xcorr.peak.max():.1f} against "
                   f"the bound {xcorr.bound:.1f}")
    if excess > MAX_EXCESS:
        out.append(f"the twin leaves {excess:.2f} times the sensor noise unexplained")
    if "bw_alpha" in at_bound:
        out.append("no hysteresis found (alpha at 0): beta and gamma are not identified")
    rest = [p for p in at_bound if p not in ("bw_alpha", "bw_asymmetry")]
    if rest:
        out.append("parameters on a bound of the fit: " + ", ".join(rest))
    return out
