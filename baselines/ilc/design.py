"""ILC's design (:class:`ILCDesign`), its input paths and its default noise seeds."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

# the seeds are the protocol's, under the names this package has used: the test runs'
# noise seeds (never used to learn), the default noise seed of trial ``j``
# (``TRIAL_SEED_BASE + j``) and the first of the identification runs
from ztt_env.protocol import ILC_IDENTIFICATION_SEED_BASE as IDENTIFICATION_SEED_BASE
from ztt_env.protocol import ILC_TRIAL_SEED_BASE as TRIAL_SEED_BASE
from ztt_env.protocol import TEST_NOISE_SEEDS as TEST_SEEDS
from ztt_env.references import DEFAULT_AMPLITUDE
from ztt_env.validation import check_choice, check_int, check_number, check_vector

__all__ = ["PATHS", "TEST_SEEDS", "TRIAL_SEED_BASE", "IDENTIFICATION_SEED_BASE",
           "EXCITATION_SALT", "FULL_REACH", "FFT_WORKERS", "ILCDesign"]

#: Input paths of the learned feed-forward: a reference offset (serial ILC) and an
#: effort at the plant input (parallel ILC).
PATHS: tuple[str, ...] = ("reference", "effort")
_AXES_SI = "(Z [m], theta_x [rad], theta_y [rad])"
EXCITATION_SALT = 0x11C
#: Reach (smallest singular value of ``G L``) from which a path set counts as covering
#: every axis (the regularised inverse gives 0.999 where the model is well conditioned).
FULL_REACH = 0.9
#: Threads of the learning update's FFTs (one per input or axis column, so the result is
#: the same for any number): every core.
FFT_WORKERS = -1


@dataclass(frozen=True)
class ILCDesign:
    """Design of the learning: trials, filters and identification experiment.

    The defaults were chosen on ``random`` validation curves (seeds 10 000–19 999,
    docs/reports/ilc.md "How the defaults were chosen"), never on a test cell.

    Parameters
    ----------
    trials : int
        Learning trials after the base trial (trial 0 runs the base alone), >= 1.
        Default 10.
    gain : float
        Learning gain ``α`` in (0, 1]: the fraction of the error each trial removes
        where the model is exact and trusted. Default 0.5.
    q_bandwidth_hz : float
        Cut-off of the Butterworth filter whose squared magnitude is the zero-phase
        Q-filter [Hz], below Nyquist. Default 1000.
    q_order : int
        Order of that Butterworth filter (the zero-phase Q has twice the order).
        Default 2.
    paths : tuple of str
        Input paths learned, a non-empty subset of :data:`PATHS` in that order:
        ``("reference",)`` is serial ILC, ``("effort",)`` parallel ILC.
        Default both.
    mimo : bool
        Invert the full 3 × n_in model (True) or only its per-axis diagonal
        blocks (False, no coupling). Default True.
    regularization : float
        Tikhonov term ``δ`` of the inverse, on the scaled model, >= 0. Default 1e-3.
    effort_weight : float
        Relative cost of the effort path in the minimum-norm inverse, > 0. Default 1.
    excitation_rms : tuple of 3 float
        RMS of the identification excitation per axis, as a pose (Z [m],
        theta_x [rad], theta_y [rad]); an effort channel gets the effort of that
        static pose. Default (20 nm, 1.2 µrad, 1.2 µrad): about 17 times the
        pose-noise floor.
    excitation_band_hz : float
        Band edge of the excitation (4th-order Butterworth on white noise) [Hz].
        Default 2000.
    identification_repeats : int
        Independent repeats of the identification experiment, >= 2 (their spread
        measures the model's uncertainty, their unperturbed runs the sensor's
        share of the error). Default 4.
    fir_length : int
        Causal lags of the identified FIR [samples], >= 16. Default 2048 (0.2 s).
    fir_noncausal : int
        Non-causal lags of the FIR [samples], >= 0 (the base uses the reference's
        derivatives, taken by central differences). Default 32.
    fir_ridge : float
        Ridge on the FIR normal equations, relative to their diagonal, >= 0.
        Default 1e-3.
    integral_action : bool
        Constrain the FIR to the static gain of a loop with integral action
        (reference → pose ``I``, effort → pose 0). Default True.
    paired : bool
        Difference two excited runs per channel (True) or one excited run and
        the mean unperturbed run (False). Default True.
    trust_full, trust_sigma : float
        Model trust weight: with ``u(ω)`` = ``trust_sigma`` standard errors of the
        mean model through the inverse (the relative model error), the learning
        is full for ``u <= trust_full`` and falls linearly to 0 at ``u = 1``.
        ``trust_sigma = 0`` switches the weight off. Defaults 0.5 and 3.
    prior_band_hz : float
        Below this frequency [Hz], where the model is not trusted or the chosen
        path set cannot move every axis, the learning falls back on the identity
        on the reference path (P-type ILC, ``L = I``: an integrating loop's
        complementary sensitivity tends to ``I`` at low frequency, and
        ``|1 − α T| < 1`` needs only ``Re T > α |T|² / 2``), with the weight
        ``1 − trust · min(1, reach / 0.9)`` (:attr:`LearningFilter.prior`);
        0 switches it off. Default 10.
    snr_weight : bool
        Weight each axis's error per band by ``D / (D + snr_margin · N)``, ``D``
        and ``N`` the repeating and non-repeating power of the base's error.
        Default True.
    snr_margin : float
        See ``snr_weight``, > 0. Default 1.
    band_ratio : float
        Width of the frequency bands (upper over lower edge, > 1) over which the
        weights are averaged. Default 1.1.
    scale : tuple of 3 float
        Axis scale of the model and the inverse (Z [m], theta_x [rad], theta_y
        [rad]). Default
        :data:`ztt_env.references.DEFAULT_AMPLITUDE`.
    """

    trials: int = 10
    gain: float = 0.5
    q_bandwidth_hz: float = 1000.0
    q_order: int = 2
    paths: tuple[str, ...] = PATHS
    mimo: bool = True
    regularization: float = 1e-3
    effort_weight: float = 1.0
    excitation_rms: tuple[float, float, float] = (20e-9, 1.2e-6, 1.2e-6)
    excitation_band_hz: float = 2000.0
    identification_repeats: int = 4
    fir_length: int = 2048
    fir_noncausal: int = 32
    fir_ridge: float = 1e-3
    integral_action: bool = True
    paired: bool = True
    trust_full: float = 0.5
    trust_sigma: float = 3.0
    prior_band_hz: float = 10.0
    snr_weight: bool = True
    snr_margin: float = 1.0
    band_ratio: float = 1.1
    scale: tuple[float, float, float] = tuple(float(x) for x in DEFAULT_AMPLITUDE)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "trials", check_int("trials", self.trials, 1))
        s(self, "gain", check_number("gain", self.gain, 0.0, 1.0, lo_open=True))
        s(self, "q_bandwidth_hz", check_number("q_bandwidth_hz", self.q_bandwidth_hz, 0.0,
                                               lo_open=True, unit="Hz"))
        s(self, "q_order", check_int("q_order", self.q_order, 1, 8))
        paths = tuple(self.paths) if not isinstance(self.paths, str) else (self.paths,)
        for p in paths:
            check_choice("path", p, PATHS)
        if not paths or len(set(paths)) != len(paths) or list(paths) != sorted(
                paths, key=PATHS.index):
            raise ValueError(f"paths={self.paths!r} must be a non-empty subset of {PATHS} in "
                             "that order")
        s(self, "paths", paths)
        for name in ("mimo", "integral_action", "paired", "snr_weight"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name}={getattr(self, name)!r} must be a bool")
            s(self, name, bool(getattr(self, name)))
        s(self, "regularization", check_number("regularization", self.regularization, 0.0))
        s(self, "effort_weight", check_number("effort_weight", self.effort_weight, 0.0,
                                              lo_open=True))
        s(self, "excitation_rms", tuple(float(x) for x in check_vector(
            "excitation_rms", self.excitation_rms, positive=True, what=_AXES_SI)))
        s(self, "excitation_band_hz", check_number("excitation_band_hz",
                                                   self.excitation_band_hz, 0.0,
                                                   lo_open=True, unit="Hz"))
        s(self, "identification_repeats", check_int("identification_repeats",
                                                    self.identification_repeats, 2))
        s(self, "fir_length", check_int("fir_length", self.fir_length, 16))
        s(self, "fir_noncausal", check_int("fir_noncausal", self.fir_noncausal, 0))
        s(self, "fir_ridge", check_number("fir_ridge", self.fir_ridge, 0.0))
        s(self, "trust_full", check_number("trust_full", self.trust_full, 0.0, 1.0,
                                           hi_open=True))
        s(self, "trust_sigma", check_number("trust_sigma", self.trust_sigma, 0.0))
        s(self, "prior_band_hz", check_number("prior_band_hz", self.prior_band_hz, 0.0,
                                              unit="Hz"))
        s(self, "snr_margin", check_number("snr_margin", self.snr_margin, 0.0, lo_open=True))
        s(self, "band_ratio", check_number("band_ratio", self.band_ratio, 1.0, lo_open=True))
        s(self, "scale", tuple(float(x) for x in check_vector(
            "scale", self.scale, positive=True, what=_AXES_SI)))

    @property
    def n_inputs(self) -> int:
        """Number of input channels, ``3 · len(paths)``."""
        return 3 * len(self.paths)

    def to_dict(self) -> dict[str, Any]:
        """Return the design as a JSON-serialisable dictionary."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in fields(self)}

    def replace(self, **changes: Any) -> ILCDesign:
        """Return a copy with some fields changed (validated)."""
        return ILCDesign(**{**{f.name: getattr(self, f.name) for f in fields(self)}, **changes})

