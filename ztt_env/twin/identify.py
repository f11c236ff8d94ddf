"""``ztt identify``'s library part: fit a twin to a run and judge the fit.

:func:`identify` runs the grey-box fit (:mod:`ztt_env.twin.fit`) and the checks
(:mod:`ztt_env.twin.checks`) and returns an :class:`Identification`, whose
:meth:`~Identification.to_dict` is ``identify.json`` and whose ``twin`` is ``twin.json``
(a ``--plant`` file).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ztt_env.paper import AXES
from ztt_env.params import StageParams
from ztt_env.twin import checks
from ztt_env.twin.fit import PARAM_NAMES, TwinFit, fit_twin
from ztt_env.twin.records import Record

__all__ = ["Identification", "identify", "UNITS"]

#: Unit of each reported parameter.
UNITS = {**{f"omega_{a}": "rad/s" for a in AXES}, **{f"zeta_{a}": "-" for a in AXES},
         "dc_gain_Z": "m/effort unit", "dc_gain_theta_x": "rad/effort unit",
         "dc_gain_theta_y": "rad/effort unit",
         **{n: "-" for n in PARAM_NAMES if n.startswith("coupling_")},
         "bw_alpha": "-", "bw_beta": "1/V", "bw_gamma": "1/V", "noise_std": "m"}


@dataclass
class Identification:
    """A twin, the fit that made it and how well it fits.

    Attributes
    ----------
    fit : TwinFit
        The grey-box fit (parameters, standard errors, the twin's output).
    fit_pct : dict
        ``{"fitting": {axis: %}, "validation": {axis: %}}`` (normalised RMSE fit).
    white, xcorr : checks.CorrelationTest
        The residual tests on the fitting data.
    excess : float
        Gap residual RMS over the sensor noise's (ADC included) on the fitting data.
    warnings : list of str
        Reasons to distrust the twin (empty if none).
    seconds : float
        Time of the whole identification [s].
    """

    fit: TwinFit
    fit_pct: dict
    white: checks.CorrelationTest
    xcorr: checks.CorrelationTest
    excess: float
    warnings: list
    seconds: float

    @property
    def twin(self) -> StageParams:
        """The twin's parameters."""
        return self.fit.params

    def to_dict(self, nominal: StageParams | None = None) -> dict:
        """Return ``identify.json``'s content.

        Every estimate with its standard error, unit and nominal value, the fits, the
        residual tests, the warnings, the zero pose (the rest segment's mean, subtracted
        from the data) and the time taken; SI units throughout.
        """
        nom = StageParams() if nominal is None else nominal
        est = self.fit.estimates()
        nominal_values = _flat(nom)
        params = {name: {"value": v, "se": se, "unit": UNITS[name],
                         "nominal": nominal_values[name]} for name, (v, se) in est.items()}
        params["noise_std"] = {"value": self.fit.noise_std, "se": self.fit.noise_se,
                               "unit": "m", "nominal": nom.noise_std}
        return {
            "parameters": params,
            "at_bound": list(self.fit.at_bound),
            "unidentified": list(self.fit.unidentified),
            "fixed": ["jinv", "probe_radius", "probe_angles_deg", "gap0", "probe_range",
                      "stroke_per_volt", "v_bias", "v_min", "v_max", "adc_bits",
                      "vel_cutoff_hz"],
            "fit_percent": self.fit_pct,
            "whiteness": self.white.to_dict(),
            "cross_correlation": self.xcorr.to_dict(),
            "residual_over_noise": self.excess,
            "warnings": list(self.warnings),
            "segments": {k: [int(a), int(b)] for k, (a, b) in self.fit.bounds.items()},
            "zero_pose": {ax: float(self.fit.zero[i]) for i, ax in enumerate(AXES)},
            "iterations": int(self.fit.iterations),
            "seconds": {**{k: round(v, 3) for k, v in self.fit.seconds.items()},
                        "identify": round(self.seconds, 3)},
        }


def _flat(p: StageParams) -> dict[str, float]:
    """Return the reported parameters of a plant, keyed as :data:`UNITS`."""
    c = np.asarray(p.coupling)
    out = {}
    for i, ax in enumerate(AXES):
        out[f"omega_{ax}"] = p.omega[i]
        out[f"zeta_{ax}"] = p.zeta[i]
        out[f"dc_gain_{ax}"] = p.dc_gain[i]
    for name in PARAM_NAMES:
        if name.startswith("coupling_"):
            out[name] = float(c[int(name[-2]) - 1, int(name[-1]) - 1])
    out.update(bw_alpha=p.bw_alpha, bw_beta=p.bw_beta, bw_gamma=p.bw_gamma)
    return out


def identify(rec: Record, params: StageParams | None = None,
             log: Callable[[str], None] | None = None) -> Identification:
    """Fit a twin to a run of the identification experiment and check it.

    Parameters
    ----------
    rec : Record
        The run: voltages and measured pose (:func:`ztt_env.twin.records.read_record`).
    params : StageParams, optional
        Template: what the fit keeps (geometry, stroke, amplifier, ADC); default the
        paper's stage.
    log : callable, optional
        Receives progress lines.

    Returns
    -------
    Identification
    """
    t0 = time.perf_counter()
    tmpl = StageParams() if params is None else params
    fit = fit_twin(rec, tmpl, log=log)
    val = slice(*fit.bounds["validation"])
    fit_end = fit.bounds["validation"][0]
    fitting = slice(fit.bounds["multisine"][0], fit_end)
    fit_pct = {"fitting": checks.fit_percent(fit.data[fitting], fit.model[fitting]),
               "validation": checks.fit_percent(fit.data[val], fit.model[val])}
    geom = tmpl.probe_geometry
    resid = (fit.data[fitting] - fit.model[fitting]) @ geom.T
    white = checks.whiteness(resid)
    xcorr = checks.cross_correlation(resid, rec.volts[fitting] - tmpl.v_bias)
    noise_rms = np.sqrt(fit.noise_std ** 2 + (tmpl.adc_lsb ** 2 / 12.0
                                               if tmpl.quantization else 0.0))
    excess = float(np.sqrt(np.mean(resid ** 2)) / max(noise_rms, 1e-30))
    warns = checks.warnings(fit_pct["validation"], white, xcorr, excess, fit.at_bound)
    return Identification(fit=fit, fit_pct=fit_pct, white=white, xcorr=xcorr, excess=excess,
                          warnings=warns, seconds=time.perf_counter() - t0)
