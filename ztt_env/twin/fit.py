"""The grey-box fit of a twin: the simulator's own parameters, fitted by the simulator.

From a run of the identification experiment (:mod:`ztt_env.twin.design`):

1. **Noise.** The rest segment's probe gaps (the measured pose mapped back through the
   probe geometry) give the sensor noise, less the ADC's share ``LSB² / 12`` (Sheppard's
   correction); the segment's mean pose is the stage's zero, subtracted from the data.
2. **Linear start.** The multisine's FRF gives ω, ζ per axis and the small-signal gains,
   from which ``G0`` and the coupling follow (:mod:`ztt_env.twin.linear`).
3. **Grey box.** Levenberg–Marquardt on every fitted parameter at once: ω, ζ, ``G0`` per
   axis, the six coupling entries and the Bouc–Wen α, ``s = β + γ`` and the asymmetry
   ``(β − γ) / s`` in [0, 1] (the bounded, dissipative loop ``0 ≤ γ ≤ β`` that
   :class:`ztt_env.StageParams` allows). The model is the compiled plant
   (:meth:`ztt_env.plant.Plant.run_pose`, noise and ADC off) driven by the run's
   voltages; the residual is the difference of the probe gaps over the noise, so the
   residuals are independent with unit variance when the model is right, and the
   parameters' standard errors are ``s² (JᵀJ)⁻¹`` with ``J`` the finite-difference
   Jacobian (one batched run of 1 + 18 plants per iteration). This is the output-error,
   time-domain route of Ismail, Ikhouane and Rodellar (2009, §5) for the Bouc–Wen part,
   started from the frequency-domain estimate of the linear part as MATLAB's ``greyest``
   is started from an ``idgrey`` guess.

Kept at their nominal values (``params``): the geometry (``Jinv``, probes), the stroke,
the bias, the amplifier range and lag, the ADC and the velocity filter.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ztt_env.params import StageParams
from ztt_env.plant import Plant
from ztt_env.twin.design import segments
from ztt_env.twin.linear import LinearStart, fit_linear, frf, gains_and_coupling
from ztt_env.twin.records import Record, volts_to_effort

__all__ = ["PARAM_NAMES", "TwinFit", "fit_twin", "noise_estimate", "twin_params",
           "simulate_record", "OFF_DIAGONAL"]

#: Off-diagonal entries of the coupling matrix, in the parameter vector's order.
OFF_DIAGONAL: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
_AX = ("Z", "theta_x", "theta_y")
#: Names of the grey-box parameter vector's entries.
PARAM_NAMES: tuple[str, ...] = (
    *(f"omega_{a}" for a in _AX), *(f"zeta_{a}" for a in _AX), *(f"dc_gain_{a}" for a in _AX),
    *(f"coupling_{i + 1}{j + 1}" for i, j in OFF_DIAGONAL), "bw_alpha", "bw_beta_plus_gamma",
    "bw_asymmetry")
_N_LOG = 9  # ω, ζ and G0 are fitted as logarithms
_MAX_ITER = 30
#: A step that lowers the cost (a chi-square: residuals over the noise) by less than this
#: ends the fit: the parameters are then within a tenth of a standard error of the optimum.
_TOL_COST = 0.01


def noise_estimate(rec: Record, params: StageParams,
                   bounds: tuple[int, int]) -> tuple[float, float, np.ndarray]:
    """Return the gap noise std [m], its standard error and the zero pose (3,) [m, rad].

    From the rest segment ``bounds`` of a run: the gaps' variance about their means, pooled
    over the three probes, less ``LSB² / 12``.
    """
    a, b = bounds
    gaps = rec.pose[a:b] @ params.probe_geometry.T
    var = float(np.mean(np.var(gaps, axis=0, ddof=1)))
    var_adc = params.adc_lsb ** 2 / 12.0 if params.quantization else 0.0
    sigma = float(np.sqrt(max(var - var_adc, 0.0)))
    n = 3 * (b - a)
    se = float(np.sqrt(var / (2.0 * n)) * np.sqrt(var) / max(sigma, 1e-30))
    return sigma, se, rec.pose[a:b].mean(axis=0)


def twin_params(theta: np.ndarray, template: StageParams) -> StageParams:
    """Return the plant of parameter vector ``theta`` (see :data:`PARAM_NAMES`)."""
    ex = np.exp(theta[:_N_LOG])
    c = np.zeros((3, 3))
    for k, (i, j) in enumerate(OFF_DIAGONAL):
        c[i, j] = theta[_N_LOG + k]
    alpha, s, a = (float(x) for x in theta[15:18])
    return template.replace(omega=tuple(ex[0:3]), zeta=tuple(ex[3:6]), dc_gain=tuple(ex[6:9]),
                            coupling=c, bw_alpha=alpha, bw_beta=0.5 * s * (1.0 + a),
                            bw_gamma=0.5 * s * (1.0 - a), cross_coupling=True)


def _theta(p: StageParams) -> np.ndarray:
    c = np.asarray(p.coupling)
    return np.concatenate([np.log(p.omega), np.log(p.zeta), np.log(p.dc_gain),
                           [c[i, j] for i, j in OFF_DIAGONAL],
                           [p.bw_alpha, p.bw_beta + p.bw_gamma,
                            (p.bw_beta - p.bw_gamma) / (p.bw_beta + p.bw_gamma)]])


# lower and upper bounds of theta (the logs are free; C within the StageParams range;
# alpha below 0.95; beta + gamma > 0 so that a loop with alpha > 0 stays bounded; the
# asymmetry (beta - gamma) / (beta + gamma) in [0, 1], i.e. 0 <= gamma <= beta)
_LO = np.array([-np.inf] * 9 + [-0.45] * 6 + [0.0, 1e-4, 0.0])
_HI = np.array([np.inf] * 9 + [0.45] * 6 + [0.95, 1.0, 1.0])
# finite-difference steps: relative for the logs, absolute for the rest
_STEP = np.array([1e-6] * 9 + [1e-5] * 6 + [1e-4, 1e-5, 1e-4])


def simulate_record(params: StageParams | list[StageParams], volts: np.ndarray) -> np.ndarray:
    """Return the noise-free true pose (n_plants, n, 3) of plants driven by ``volts`` (n, 3).

    The voltages reach the plants through the nominal allocation
    (:func:`ztt_env.twin.records.volts_to_effort`), as on the stage.
    """
    plist = [params] if isinstance(params, StageParams) else list(params)
    quiet = [p.replace(sensor_noise=False, quantization=False) for p in plist]
    u = volts_to_effort(volts, plist[0])
    return Plant(quiet, seed=list(range(len(quiet)))).run_pose(u)


@dataclass
class TwinFit:
    """A fitted twin and what the fit knows of it.

    Attributes
    ----------
    params : StageParams
        The twin (noise from the rest segment; every other unfitted field from the
        template).
    theta, se : numpy.ndarray, shape (18,)
        The parameter vector (:data:`PARAM_NAMES`; ω, ζ, G0 as logs) and its standard
        errors.
    cov : numpy.ndarray, shape (18, 18)
        Covariance of ``theta``.
    noise_std, noise_se : float
        Gap noise std and its standard error [m].
    zero : numpy.ndarray, shape (3,)
        The rest segment's mean pose, subtracted from the data [m, rad].
    bounds : dict
        The record's segments.
    model : numpy.ndarray, shape (n, 3)
        The twin's noise-free pose over the whole record (zero subtracted data frame).
    data : numpy.ndarray, shape (n, 3)
        The record's pose less ``zero``.
    start : LinearStart
        The linear estimate the fit started from.
    iterations : int
        Levenberg–Marquardt iterations.
    seconds : dict of str to float
        Time taken by each stage.
    at_bound : list of str
        Parameters that ended on a bound (held there; standard error 0).
    unidentified : list of str
        Parameters the data do not move (standard error NaN).
    """

    params: StageParams
    theta: np.ndarray
    se: np.ndarray
    cov: np.ndarray
    noise_std: float
    noise_se: float
    zero: np.ndarray
    bounds: dict
    model: np.ndarray
    data: np.ndarray
    start: LinearStart
    iterations: int
    seconds: dict = field(default_factory=dict)
    at_bound: list = field(default_factory=list)
    unidentified: list = field(default_factory=list)

    def estimates(self) -> dict[str, tuple[float, float]]:
        """Return each fitted parameter in natural units with its standard error.

        ω [rad/s], ζ [-], G0 [m or rad per effort unit], coupling [-], α [-], β and γ
        [1/V]; β and γ from ``s = β + γ`` and ``a = (β - γ) / s`` with their covariance
        (``β = s (1 + a) / 2``, ``γ = s (1 - a) / 2``).
        """
        out: dict[str, tuple[float, float]] = {}
        for k, name in enumerate(PARAM_NAMES[:15]):
            if k < _N_LOG:
                v = float(np.exp(self.theta[k]))
                out[name] = (v, v * float(self.se[k]))
            else:
                out[name] = (float(self.theta[k]), float(self.se[k]))
        out["bw_alpha"] = (float(self.theta[15]), float(self.se[15]))
        c = self.cov[16:18, 16:18]
        s, a = (float(x) for x in self.theta[16:18])
        for name, sign in (("bw_beta", 1.0), ("bw_gamma", -1.0)):
            grad = np.array([0.5 * (1.0 + sign * a), 0.5 * sign * s])
            sd = float(np.sqrt(max(grad @ c @ grad, 0.0)))
            out[name] = (0.5 * s * (1.0 + sign * a),
                         float("nan") if np.isnan(self.se[16:18]).any() else sd)
        return out


def _residuals(model: np.ndarray, data: np.ndarray, geom: np.ndarray,
               sigma: float) -> np.ndarray:
    """Return the probe-gap residuals ``M (model - data) / sigma``, flattened (3 n,)."""
    d = (model - data) / sigma
    # three fused products: numpy's matmul is slow for an inner size of 3
    g = d[:, 0:1] * geom[:, 0] + d[:, 1:2] * geom[:, 1] + d[:, 2:3] * geom[:, 2]
    return g.ravel()


def _start(rec: Record, tmpl: StageParams, bounds: dict,
           say: Callable[[str], None]) -> tuple[LinearStart, StageParams]:
    """Return the linear estimate of the multisine and the plant the grey box starts at.

    A start the data cannot give (a broken experiment) falls back on the template's
    values, and the grey box goes on from there.
    """
    start = fit_linear(frf(rec.volts, rec.pose, bounds["multisine"], tmpl.dt), tmpl.dt)
    g0, c = gains_and_coupling(start.gain, tmpl)
    g0 = np.where(np.isfinite(g0) & (g0 > 0.0), g0, np.asarray(tmpl.dc_gain))
    c = np.where(np.isfinite(c), np.clip(c, -0.45, 0.45), np.asarray(tmpl.coupling))
    ok = np.isfinite(start.omega) & (start.omega > 0.0) & (start.omega < 0.5 * np.pi / tmpl.dt)
    p0 = tmpl.replace(omega=tuple(np.where(ok, start.omega, tmpl.omega)),
                      zeta=tuple(np.clip(np.nan_to_num(start.zeta, nan=0.03), 1e-3, 0.9)),
                      dc_gain=tuple(g0), coupling=c)
    say(f"linear start: f = {', '.join(f'{w / 2 / np.pi:.2f}' for w in start.omega)} Hz, "
        f"zeta = {', '.join(f'{z:.4f}' for z in start.zeta)}")
    return start, p0


def _levenberg_marquardt(theta: np.ndarray, batch: Callable[[list[np.ndarray]], np.ndarray],
                         residuals: Callable[[np.ndarray], np.ndarray],
                         say: Callable[[str], None]) -> tuple[np.ndarray, float, int, int,
                                                              np.ndarray]:
    """Minimise the squared residuals over the box ``[_LO, _HI]`` from ``theta``.

    ``batch`` runs the plants of a list of parameter vectors (one compiled call) and
    ``residuals`` maps one run's pose to its residual vector. Each iteration runs
    ``theta`` and its 18 forward-difference neighbours in one batch.

    Returns
    -------
    theta, cost, n_residuals, iterations, jtj
        The solution, its cost, the residual count, the iterations run and ``JᵀJ`` of the
        last Jacobian.
    """
    n_p = len(theta)
    r = residuals(batch([theta])[0])
    cost = float(r @ r)
    lam = 1e-3
    it = 0
    jac = np.empty((r.size, n_p))
    jtj = np.eye(n_p)
    for it in range(1, _MAX_ITER + 1):
        steps = _STEP.copy()
        # step inward at an upper bound so the column stays inside the box
        sign = np.where(theta + steps > _HI, -1.0, 1.0)
        pert = [theta + sign[k] * steps[k] * np.eye(n_p)[k] for k in range(n_p)]
        out = batch([theta, *pert])
        r = residuals(out[0])
        cost = float(r @ r)
        for k in range(n_p):
            jac[:, k] = (residuals(out[k + 1]) - r) / (sign[k] * steps[k])
        jtj = jac.T @ jac
        grad = jac.T @ r
        improved = False
        for _ in range(12):
            a = jtj + lam * np.diag(np.maximum(np.diag(jtj), 1e-12))
            step = -np.linalg.lstsq(a, grad, rcond=None)[0]
            trial = np.clip(theta + step, _LO, _HI)
            r_new = residuals(batch([trial])[0])
            c_new = float(r_new @ r_new)
            if c_new < cost:
                improved = True
                gain = cost - c_new
                theta, cost = trial, c_new
                lam = max(lam / 10.0, 1e-9)
                break
            lam *= 10.0
        say(f"iteration {it}: cost {cost / r.size:.6f} per residual, lambda {lam:.1e}")
        if not improved or gain < _TOL_COST:
            break
    return theta, cost, r.size, it, jtj


def _covariance(theta: np.ndarray, cost: float, n_res: int,
                jtj: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[int], list[int]]:
    """Return ``cov``, ``se``, the parameters on a bound and those the data do not move.

    The covariance is ``s² (JᵀJ)⁻¹`` at the solution over the parameters that are free
    there: one on a bound is held by it (standard error 0), and one the data do not move
    (alpha = 0 leaves beta and gamma without effect) has no standard error (NaN).
    """
    n_p = len(theta)
    at_bound = [k for k in range(n_p) if np.isfinite(_LO[k])
                and (theta[k] <= _LO[k] + _STEP[k] or theta[k] >= _HI[k] - _STEP[k])]
    diag = np.diag(jtj)
    dead = [k for k in range(n_p) if not diag[k] > 1e-9 * diag.max()]
    free = [k for k in range(n_p) if k not in at_bound and k not in dead]
    s2 = cost / max(n_res - len(free), 1)
    cov = np.zeros((n_p, n_p))
    cov[np.ix_(free, free)] = s2 * np.linalg.inv(jtj[np.ix_(free, free)])
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se[dead] = np.nan
    return cov, se, at_bound, dead


def fit_twin(rec: Record, params: StageParams | None = None,
             log: Callable[[str], None] | None = None) -> TwinFit:
    """Fit a twin to a run of the identification experiment.

    Parameters
    ----------
    rec : Record
        The run (its ``volts`` and ``pose``; :func:`ztt_env.twin.records.read_record`).
    params : StageParams, optional
        Template of the twin: the fields the fit keeps (geometry, stroke, amplifier,
        ADC) and the Bouc–Wen start; default the paper's stage.
    log : callable, optional
        Receives one line per stage and per iteration.

    Returns
    -------
    TwinFit
    """
    say = log or (lambda _m: None)
    tmpl = StageParams() if params is None else params
    tmpl = tmpl.replace(hysteresis=True, cross_coupling=True)
    t0 = time.perf_counter()
    seconds: dict[str, float] = {}
    bounds = segments(len(rec.t), tmpl.dt)
    sigma, sigma_se, zero = noise_estimate(rec, tmpl, bounds["rest"])
    data = rec.pose - zero
    seconds["noise"] = time.perf_counter() - t0
    say(f"noise {sigma * 1e9:.3f} nm")
    start, p0 = _start(Record(t=rec.t, volts=rec.volts, pose=data), tmpl, bounds, say)
    seconds["linear"] = time.perf_counter() - t0 - seconds["noise"]

    fit_end = bounds["validation"][0]
    volts = rec.volts[:fit_end]
    y = data[:fit_end]
    geom = tmpl.probe_geometry
    w_sigma = max(sigma, 0.1 * tmpl.adc_lsb)
    t1 = time.perf_counter()
    theta, cost, n_res, it, jtj = _levenberg_marquardt(
        _theta(p0),
        lambda thetas: simulate_record([twin_params(th, tmpl) for th in thetas], volts),
        lambda pose: _residuals(pose, y, geom, w_sigma), say)
    seconds["grey_box"] = time.perf_counter() - t1
    cov, se, at_bound, dead = _covariance(theta, cost, n_res, jtj)
    twin = twin_params(theta, tmpl).replace(noise_std=sigma, sensor_noise=tmpl.sensor_noise)
    model = simulate_record(twin, rec.volts)[0]
    seconds["total"] = time.perf_counter() - t0
    return TwinFit(params=twin, theta=theta, se=se, cov=cov, noise_std=sigma,
                   noise_se=sigma_se, zero=zero, bounds=bounds, model=model, data=data,
                   start=start, iterations=it, seconds=seconds,
                   at_bound=[PARAM_NAMES[k] for k in at_bound],
                   unidentified=[PARAM_NAMES[k] for k in dead])
