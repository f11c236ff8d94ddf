"""The least-squares fit of the linear residual actor before reinforcement learning.

With ``--features reference`` and a linear actor, the residual of axis ``k``
is ``s_k · squash(w_k · φ_k)``: a feed-forward filter of the reference
lookahead ``φ_k`` (its ``n`` samples relative to now, as the env observes
them). Such a residual depends on the reference alone, so the closed loop's
true-pose error is, to first order, the base's error plus a sum of the
closed loop's responses to each feature column. That makes the best weights
on a set of training curves a least-squares problem, solved here directly
instead of by a critic's gradient:

1. On ``n_curves`` ``random`` curves of the train split (docs/model.md §7;
   with bands, :func:`agents.curves.curve_bands`, a curve in each band in
   turn), on training plants and with sensor noise, run the base alone, then
   once per feature column with that column as the residual
   (``baselines.simulate``, ``residual=``); the differences are the regressors.
2. Solve the ridge least-squares problem for the weights [effort units per
   unit feature] that minimise the true-pose error, each curve and axis
   weighted by ``1 / e_base²`` (its error relative to the base, as the §7
   score counts it).
3. The bound: unless given, :func:`agents.env_settings.default_bound`
   (:data:`agents.env_settings.BOUND_FACTOR` times the base's cancelling effort; the
   largest residual the fit asks for on the training curves is recorded as
   ``peak``).
4. Gauss-Newton steps through the squashing function (``tanh`` for SAC and
   TD3, ``clip`` for PPO) and the plant's nonlinearities (hysteresis, the SMC
   boundary layer), from closed-loop runs at the current weights, each step
   kept only if it lowers the objective.

With ``--features all`` (the default) the residual of axis ``k`` also
weighs that axis's measured error, velocity, base effort and NDO estimate
(:func:`observation_inputs`). It then feeds the sensor noise back, and the
closed loop's response to a weight depends on all the weights: the fit is
run in the loop (``_fit_in_loop``), each Gauss-Newton step from
finite-difference runs of the compiled vector env with one linear policy per
sub-env, Levenberg-Marquardt damped, with a line search.

The fitted weights are loaded into the actor mean's output layer
(:func:`load_feedforward`); the learner then trains from there. Everything
here uses training curves and training plants only; the validation curves
judge the result.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from agents.config import AgentConfig
from agents.curves import training_set
from agents.env_settings import default_bound
from agents.hyper import INIT_CURVES, INIT_ITERS
from agents.layout import check_layout, config_layout
from agents.least_squares import (
    FEEDBACK_STEP,
    LOOKAHEAD_STEP,
    damped_step,
    error_ratio,
    gauss_newton_step,
    relative_weights,
)
from agents.rl.features import feature_index
from agents.rl.learners import ACTOR_SQUASH, actor_mean_layers, algo_name
from agents.rollout import agent_residuals
from baselines import simulate
from ztt_env.envs.layout import (
    OBS_DHAT,
    OBS_ERROR,
    OBS_LOOKAHEAD,
    OBS_UBASE,
    OBS_VEL,
    lookahead_entry,
)
from ztt_env.loop.features import LOOKAHEAD_SCALE
from ztt_env.references import Reference
from ztt_env.validation import check_choice, check_int, check_per_axis

__all__ = ["FeedforwardFit", "lookahead_features", "observation_inputs", "fit_feedforward",
           "load_feedforward", "OPEN_LOOP_LINE_SEARCH"]

#: Fractions of a Gauss-Newton step of the feed-forward fit (``features="reference"``)
#: tried in turn; the first that lowers the objective is kept.
OPEN_LOOP_LINE_SEARCH = (1.0, 0.5, 0.25)


@dataclass
class FeedforwardFit:
    """A least-squares fit of the linear actor (see the module docstring).

    Attributes
    ----------
    weights : numpy.ndarray, shape (3, n_in)
        Pre-squash weights per axis and input (residual of axis k =
        ``scale[k] · squash(weights[k] · φ_k)``): the lookahead samples
        (``n_in = n_lookahead``) or, with ``inputs``, those entries.
    scale : numpy.ndarray, shape (3,)
        The bound [effort units].
    squash : {"tanh", "clip"}
    peak : numpy.ndarray, shape (3,)
        Largest residual of the final fit on the training curves [effort units].
    ratio : list of list of float
        Per step (0: the base alone, 1: the linear fit through the squash,
        then each Gauss-Newton step kept), the per-axis RMS over the training
        curves of the error relative to the base (``sqrt(mean(e²/e_base²))``).
    n_curves, seed : int
        Training curves used and the seed of their draw.
    wall_s : float
        Time the fit took [s].
    inputs : list of 3 lists of int, optional
        Per axis, the env-observation entries ``weights[k]`` applies to (the
        in-loop fit of ``features="all"``: :func:`observation_inputs`); None:
        axis ``k``'s lookahead samples (``weights`` of shape (3, n_lookahead)).
    """

    weights: np.ndarray
    scale: np.ndarray
    squash: str
    peak: np.ndarray
    ratio: list[list[float]] = field(default_factory=list)
    n_curves: int = 0
    seed: int = 0
    wall_s: float = 0.0
    inputs: list[list[int]] | None = None

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-serialisable record."""
        out = {"weights": self.weights.tolist(), "scale": self.scale.tolist(),
               "squash": self.squash, "peak": self.peak.tolist(), "ratio": self.ratio,
               "n_curves": self.n_curves, "seed": self.seed, "wall_s": self.wall_s}
        if self.inputs is not None:
            out["inputs"] = [list(map(int, x)) for x in self.inputs]
        return out

    def without_axes(self, axes: list[int]) -> FeedforwardFit:
        """Return this fit with the weights of ``axes`` set to zero.

        Those axes' residuals are then exactly 0 (``squash(0) = 0``): their base
        controller acts alone, up to the kinematic coupling of the other axes'
        residuals.

        Parameters
        ----------
        axes : list of int
            Axes to switch off: 0 (Z), 1 (θx), 2 (θy).

        Returns
        -------
        FeedforwardFit
            A copy; this fit is unchanged.

        Raises
        ------
        ValueError
            If an axis is not 0, 1 or 2.
        """
        bad = [a for a in axes if a not in (0, 1, 2)]
        if bad:
            raise ValueError(f"axes={list(axes)!r}: each axis must be 0 (Z), 1 (θx) or 2 (θy)")
        w = self.weights.copy()
        w[list(axes)] = 0.0
        return replace(self, weights=w)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeedforwardFit:
        """Rebuild from :meth:`to_dict`'s output."""
        return cls(weights=np.asarray(data["weights"], dtype=float),
                   scale=np.asarray(data["scale"], dtype=float), squash=str(data["squash"]),
                   peak=np.asarray(data["peak"], dtype=float), ratio=list(data["ratio"]),
                   n_curves=int(data["n_curves"]), seed=int(data["seed"]),
                   wall_s=float(data["wall_s"]),
                   inputs=([list(map(int, x)) for x in data["inputs"]]
                           if data.get("inputs") is not None else None))


def lookahead_features(reference: Reference, lookahead: tuple[int, int],
                       control_decimation: int) -> np.ndarray:
    """Return the lookahead features the env observes, held over each agent step.

    Parameters
    ----------
    reference : ztt_env.references.Reference
        The reference (``pos`` (n_steps, 3) [m, rad]).
    lookahead : (int, int)
        ``(n, spacing)``: samples ``m = 1..n`` at ``m · spacing`` agent steps ahead.
    control_decimation : int
        Plant samples per agent step.

    Returns
    -------
    numpy.ndarray, shape (n_steps, 3, n)
        At plant sample ``t``, feature ``m`` of axis ``k``: ``(r_k(t0 + m ·
        spacing · decimation) - r_k(t0)) / A_k`` with ``t0`` the start of
        ``t``'s agent step, the index clipped to the last sample and ``A`` the
        env's amplitude scale (float32-rounded, as the observation is).
    """
    n_la, spacing = (int(x) for x in lookahead)
    dec = int(control_decimation)
    pos = np.asarray(reference.pos, dtype=np.float64)
    n = pos.shape[0]
    ks = np.arange(0, n, dec)
    feats = np.empty((len(ks), 3, n_la))
    for m in range(1, n_la + 1):
        idx = np.minimum(ks + m * spacing * dec, n - 1)
        feats[:, :, m - 1] = (pos[idx] - pos[ks]) / LOOKAHEAD_SCALE
    feats = feats.astype(np.float32).astype(np.float64)
    return np.repeat(feats, dec, axis=0)[:n]


def _squash(z: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """``squash(z)`` and its derivative."""
    if kind == "tanh":
        t = np.tanh(z)
        return t, 1.0 - t * t
    inside = np.abs(z) <= 1.0
    return np.clip(z, -1.0, 1.0), inside.astype(np.float64)


class _Curves:
    """The training curves, plants and noise seeds of a fit, with the base runs."""

    def __init__(self, cfg: AgentConfig, n_curves: int, seed: int) -> None:
        self.refs, self.plants, self.noise = training_set(cfg, n_curves, seed)
        self.ctrl = cfg.controller()
        self.cfg = cfg
        self.base = [self.error(i, None) for i in range(n_curves)]
        for i, e in enumerate(self.base):
            if not np.all(np.isfinite(e)):
                raise ValueError(f"the base controller diverged on training curve {i} (reference "
                                 f"seed {self.refs[i].info['seed']}): a feed-forward cannot be "
                                 "fitted on it; use init 'zero' (--init zero)")
        # each curve and axis counts by its error relative to the base's
        self.weight = relative_weights(self.base)

    @cached_property
    def feats(self) -> list[np.ndarray]:
        """Per curve, :func:`lookahead_features` (the open-loop fit's regressors)."""
        cfg = self.cfg
        return [lookahead_features(r, cfg.lookahead, cfg.control_decimation) for r in self.refs]

    def error(self, i: int, residual: np.ndarray | None, ended: bool = False) -> np.ndarray:
        """True-pose error over the metric window of curve ``i`` (n, 3) [SI].

        inf if the run diverged, or with ``ended`` (the env ended the run that
        gave ``residual`` early, so its replay would run on with the base alone).
        """
        ref = self.refs[i]
        if ended:
            return np.full_like(ref.pos[ref.metric_start:], np.inf)
        res = simulate(ref, self.ctrl, self.plants[i], seed=self.noise[i], residual=residual)
        e = (res.q_true - ref.pos)[ref.metric_start:]
        return np.full_like(e, np.inf) if res.diverged else e

    def ratio(self, errors: list[np.ndarray]) -> np.ndarray:
        """Per axis, ``sqrt(mean over curves of mean(e²) / mean(e_base²))``, shape (3,)."""
        return error_ratio(errors, self.weight)


def _columns(curves: _Curves, i: int, e: np.ndarray, residual: np.ndarray,
             gain: np.ndarray) -> list[np.ndarray]:
    """Closed-loop responses of curve ``i`` to each feature column (axis-major)."""
    f = curves.feats[i]
    cols = []
    for k in range(3):
        for m in range(f.shape[2]):
            r = residual.copy()
            r[:, k] += gain[:, k] * f[:, k, m]
            cols.append(curves.error(i, r) - e)
    return cols


def _lookahead_inputs(lay: dict[str, Any]) -> list[list[int]]:
    """Per axis, the env-observation entries of its lookahead samples."""
    return [[lookahead_entry(m, k) for m in range(int(lay["lookahead"][0]))] for k in range(3)]


def observation_inputs(lay: dict[str, Any]) -> list[list[int]]:
    """Per axis, the env-observation entries of the in-loop fit (``features="all"``).

    Axis ``k``'s measured error, velocity, base effort, NDO estimate (if the
    base has one) and lookahead samples; not the previous action (a weight on
    it would make the residual a recursive filter).

    Parameters
    ----------
    lay : dict
        The env's observation layout (:func:`agents.layout.layout`).

    Returns
    -------
    list of 3 lists of int
    """
    return [[OBS_ERROR + k, OBS_VEL + k, OBS_UBASE + k] + ([OBS_DHAT + k] if lay["has_ndo"]
                                                           else []) + la
            for k, la in enumerate(_lookahead_inputs(lay))]


class _LinearPolicies:
    """One linear policy per sub-env, ``a = squash(W_i · obs_i)``.

    For :func:`agents.rollout.agent_residuals`, which takes any object with these
    attributes; with ``record`` it keeps the sum of the squared observations.
    """

    def __init__(self, cfg: AgentConfig, scale: np.ndarray, weights: np.ndarray, squash: str,
                 lay: dict[str, Any], record: bool = False) -> None:
        self.config = cfg
        self.env_settings = {"residual_scale": [float(x) for x in scale],
                             "reward_weights": [1.0 / 3.0] * 3}
        self.residual_scale = tuple(float(x) for x in scale)
        self.weights = weights  # (n, 3, obs_dim)
        self.squash = squash
        self.layout = lay
        self.obs_sq = np.zeros(weights.shape[2]) if record else None
        self.n_obs = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32).astype(np.float64)
        if self.obs_sq is not None:
            self.obs_sq += np.sum(o * o, axis=0)
            self.n_obs += o.shape[0]
        return _squash(np.einsum("nkj,nj->nk", self.weights, o), self.squash)[0]

    def check_env_layout(self, env_layout: dict[str, Any]) -> None:
        check_layout(self.layout, env_layout)


class _InLoop:
    """Closed-loop errors of linear policies over the observation on a fit's curves."""

    #: Parameter sets run per vector env (memory: residuals of n_curves runs each).
    CHUNK = 8

    def __init__(self, cfg: AgentConfig, curves: _Curves, scale: np.ndarray, squash: str,
                 lay: dict[str, Any]) -> None:
        self.cfg, self.curves, self.scale, self.squash, self.lay = cfg, curves, scale, squash, lay
        self.inputs = observation_inputs(lay)
        self.n_in = len(self.inputs[0])
        #: Per parameter set of the last :meth:`errors` call, the largest residual per axis.
        self.peaks: list[np.ndarray] = []

    def matrix(self, theta: np.ndarray) -> np.ndarray:
        """Weights (3, obs_dim) of the parameter vector ``theta`` (3 · n_in,)."""
        w = np.zeros((3, int(self.lay["obs_dim"])))
        for k in range(3):
            w[k, self.inputs[k]] = theta[k * self.n_in:(k + 1) * self.n_in]
        return w

    def errors(self, thetas: list[np.ndarray], record: bool = False
               ) -> tuple[list[list[np.ndarray]], np.ndarray | None]:
        """Return, per parameter set, the true-pose error of each curve.

        With ``record``, also the RMS of each observation entry over the runs.
        :attr:`peaks` keeps, per parameter set, the largest residual per axis
        [effort units].
        """
        c = self.curves
        n = len(c.refs)
        out: list[list[np.ndarray]] = []
        obs_sq, n_obs = 0.0, 0
        self.peaks = []
        for j in range(0, len(thetas), self.CHUNK):
            part = thetas[j:j + self.CHUNK]
            w = np.repeat(np.stack([self.matrix(t) for t in part]), n, axis=0)
            pol = _LinearPolicies(self.cfg, self.scale, w, self.squash, self.lay, record)
            ended: list[bool] = []
            res = agent_residuals(pol, c.refs * len(part), c.plants * len(part),
                                  c.noise * len(part), ended=ended)
            out += [[c.error(i, res[t * n + i], ended[t * n + i]) for i in range(n)]
                    for t in range(len(part))]
            self.peaks += [np.max([np.max(np.abs(res[t * n + i]), axis=0) for i in range(n)],
                                  axis=0) for t in range(len(part))]
            if record:
                obs_sq, n_obs = obs_sq + pol.obs_sq, n_obs + pol.n_obs
        return out, (np.sqrt(obs_sq / max(n_obs, 1)) if record else None)


def _fit_in_loop(cfg: AgentConfig, curves: _Curves, s: np.ndarray, squash: str, iters: int,
                 say: Callable[[str], None]) -> tuple[np.ndarray, list[list[int]],
                                                      list[np.ndarray], list[list[float]]]:
    """Gauss-Newton fit of a linear policy over :func:`observation_inputs`, run in the loop.

    The policy feeds the measured error back, so the closed loop's response to
    a weight is not a fixed regressor: each step perturbs each weight in turn
    (by :data:`agents.least_squares.LOOKAHEAD_STEP` / its input's RMS on the
    lookahead, :data:`agents.least_squares.FEEDBACK_STEP` / RMS on the feedback
    entries, whose loop is far more sensitive), runs every curve in the loop,
    and solves the Levenberg-Marquardt-damped least-squares problem; a line
    search over :data:`agents.least_squares.LINE_SEARCH` fractions of the step
    keeps the best one if it lowers the objective. The first step, from zero, is the "linear fit".

    Returns
    -------
    weights (3, n_in), inputs, peak (3,) [effort units], ratio per step kept
    """
    lay = config_layout(cfg)
    loop = _InLoop(cfg, curves, s, squash, lay)
    n_par = 3 * loop.n_in
    theta = np.zeros(n_par)
    (errs,), rms = loop.errors([theta], record=True)
    assert rms is not None
    for i, e in enumerate(errs):
        if not np.all(np.isfinite(e)):
            raise ValueError(f"the env ended the base controller's run on training curve {i} "
                             "early (safety bound or probe out of range): the in-loop fit "
                             "cannot start from it; use init 'zero' (--init zero)")
    start = OBS_LOOKAHEAD  # the lookahead's first entry
    is_la = np.array([j >= start for k in range(3) for j in loop.inputs[k]])
    rms_p = np.array([rms[j] for k in range(3) for j in loop.inputs[k]])
    live = rms_p > 0.0  # an entry that is always 0 (e.g. base "none") gets no weight
    idx = np.flatnonzero(live)
    delta = np.where(is_la, LOOKAHEAD_STEP, FEEDBACK_STEP) / np.where(live, rms_p, 1.0)
    best = curves.ratio(errs)
    ratios = [best.tolist()]
    peak = np.zeros(3)
    for it in range(iters + 1):
        trial = gauss_newton_step(lambda thetas: loop.errors(thetas)[0], theta, delta, idx, errs,
                                  curves.weight)
        name = "linear fit" if it == 0 else f"Gauss-Newton step {it}"
        if not np.mean(trial.ratio ** 2) < np.mean(best * best):
            say(f"feed-forward: {name} does not lower the error; stop")
            break
        theta, errs, best = trial.theta, trial.errors, trial.ratio
        peak = loop.peaks[trial.index]  # the line search's runs were the last ones
        ratios.append(best.tolist())
        say(f"feed-forward: {name} (x{trial.fraction}, in the loop), error "
            f"{np.round(best, 3).tolist()} of the base on {len(errs)} training curves")
    return theta.reshape(3, loop.n_in), loop.inputs, peak, ratios


def _open_loop(curves: _Curves, weights: np.ndarray, s: np.ndarray, squash: str
               ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Per curve, the error, the residual and its gain of the feed-forward ``weights``."""
    errs, resid, gains = [], [], []
    for i, f in enumerate(curves.feats):
        val, der = _squash(np.einsum("tkm,km->tk", f, weights), squash)
        resid.append(s * val)
        gains.append(s * der)
        errs.append(curves.error(i, resid[-1]))
    return errs, resid, gains


def _checked(cfg: AgentConfig, scale: Any, squash: str, n_curves: int, iters: int,
             ridge: float) -> tuple[int, int, int, np.ndarray | None]:
    """Check the arguments of :func:`fit_feedforward`: curves, steps, lookahead, the bound."""
    check_choice("squash", squash, ("tanh", "clip"))
    n_curves = check_int("n_curves", n_curves, lo=1)
    iters = check_int("iters", iters, lo=0)
    if not (np.isfinite(ridge) and ridge >= 0):
        raise ValueError(f"ridge={ridge!r} must be a finite number >= 0")
    n_la = int(cfg.lookahead[0])
    if n_la < 1:
        raise ValueError(f"lookahead={tuple(cfg.lookahead)!r}: the least-squares fit needs at "
                         "least 1 lookahead sample; use init 'zero' (--init zero)")
    given = (None if scale is None else  # [effort units]
             np.asarray(check_per_axis("scale", scale, strictly_positive=False)))
    return n_curves, iters, n_la, given


def fit_feedforward(cfg: AgentConfig, *, scale: Any = None, squash: str = "tanh",
                    n_curves: int = INIT_CURVES, iters: int = INIT_ITERS,
                    ridge: float = 1e-4,
                    seed: int | None = None,
                    log: Callable[[str], None] | None = None) -> FeedforwardFit:
    """Fit the linear actor of ``cfg`` on training curves (the module docstring).

    ``cfg.features == "all"``: in the loop over :func:`observation_inputs`;
    ``"reference"``: the feed-forward of the lookahead.

    Parameters
    ----------
    cfg : AgentConfig
        Base controller, curves (``episode_duration``, ``reference_options``,
        ``randomize``), ``lookahead`` and ``control_decimation``.
    scale : array_like of 3 float, optional
        The bound [effort units], finite and >= 0 (0: that axis has no residual); None:
        :func:`agents.env_settings.default_bound`.
    squash : {"tanh", "clip"}
        The actor's squashing function (SAC, TD3: tanh; PPO: clip).
    n_curves : int
        Training curves (and plants), >= 1.
    iters : int
        Gauss-Newton steps through the squash, >= 0 (in the loop, after the
        first step from zero).
    ridge : float
        Ridge weight relative to the mean diagonal of the normal matrix, >= 0
        (the feed-forward of ``features="reference"``; the in-loop fit is
        Levenberg-Marquardt damped instead).
    seed : int, optional
        Seed of the curves' and plants' draw (default ``cfg.seed``).
    log : callable, optional
        Receives a line per step.

    Returns
    -------
    FeedforwardFit
    """
    n_curves, iters, n_la, given = _checked(cfg, scale, squash, n_curves, iters, ridge)
    if given is not None:
        s = given
    t0 = time.perf_counter()
    seed = cfg.seed if seed is None else int(seed)
    curves = _Curves(cfg, n_curves, seed)
    say = log or (lambda line: None)
    if cfg.features == "all":
        if scale is None:
            s = np.asarray(default_bound(cfg.replace(init="lstsq")), dtype=float)
        say(f"feed-forward and feedback: in-loop fit, bound {np.round(s, 4).tolist()} effort "
            f"units, on {n_curves} training curves")
        w, inputs, peak, ratios = _fit_in_loop(cfg, curves, s, squash, iters, say)
        return FeedforwardFit(weights=w, scale=s, squash=squash, peak=peak, ratio=ratios,
                              n_curves=n_curves, seed=seed, wall_s=time.perf_counter() - t0,
                              inputs=inputs)
    ratios = [curves.ratio(curves.base).tolist()]

    # 1. linear least squares, no squash; the columns are the responses to residuals of
    # the size of the env's default bound (a residual far below it would drown in the
    # ADC's quantisation and the SMC boundary layer's response to it)
    s0 = np.asarray(default_bound(cfg.replace(init="zero")), dtype=float)  # the env's default
    zero = [np.zeros_like(f[:, :, 0]) for f in curves.feats]
    cols = [_columns(curves, i, curves.base[i], zero[i], np.broadcast_to(s0, zero[i].shape))
            for i in range(n_curves)]
    w_eff = s0[:, None] * damped_step(curves.base, cols, curves.weight,
                                      ridge=ridge).reshape(3, n_la)
    if scale is None:
        s = np.asarray(default_bound(cfg.replace(init="lstsq")), dtype=float)
    w = np.divide(w_eff, s[:, None], out=np.zeros_like(w_eff), where=s[:, None] > 0.0)

    errs, resid, gains = _open_loop(curves, w, s, squash)
    best = curves.ratio(errs)
    ratios.append(best.tolist())
    say(f"feed-forward: linear fit, bound {np.round(s, 4).tolist()} effort units, error "
        f"{np.round(best, 3).tolist()} of the base on {n_curves} training curves")
    # 2. Gauss-Newton steps through the squash and the plant's nonlinearities
    for it in range(iters):
        cols = [_columns(curves, i, errs[i], resid[i], gains[i]) for i in range(n_curves)]
        step = damped_step(errs, cols, curves.weight, ridge=ridge).reshape(3, n_la)
        for frac in OPEN_LOOP_LINE_SEARCH:
            trial = _open_loop(curves, w + frac * step, s, squash)
            r = curves.ratio(trial[0])
            if np.mean(r * r) < np.mean(best * best):
                w, (errs, resid, gains), best = w + frac * step, trial, r
                ratios.append(best.tolist())
                say(f"feed-forward: Gauss-Newton step {it + 1} (x{frac}), error "
                    f"{np.round(best, 3).tolist()} of the base")
                break
        else:
            say(f"feed-forward: Gauss-Newton step {it + 1} does not lower the error; stop")
            break
    peak = np.max([np.max(np.abs(r), axis=0) for r in resid], axis=0)
    return FeedforwardFit(weights=w, scale=s, squash=squash, peak=peak, ratio=ratios,
                          n_curves=n_curves, seed=seed, wall_s=time.perf_counter() - t0)


def load_feedforward(model: BaseAlgorithm, fit: FeedforwardFit, lay: dict[str, Any],
                     features: str) -> None:
    """Set the actor mean's output layer of ``model`` to the feed-forward ``fit``.

    Parameters
    ----------
    model : stable_baselines3 SAC, TD3 or PPO
        A learner with a linear actor (``actor_net: []``) over ``features``.
    fit : FeedforwardFit
    lay : dict
        The env's observation layout (:func:`agents.layout.layout`).
    features : {"all", "reference"}
        The observation entries the policy sees.

    Raises
    ------
    ValueError
        The actor is not linear in the observation, the fit was made through
        another squash or for another layout, or it weighs entries the actor
        does not see.
    """
    want = ACTOR_SQUASH[algo_name(model)]
    if fit.squash != want:
        raise ValueError(f"the fit was made through {fit.squash!r}, but this learner's actor "
                         f"squashes with {want!r}")
    idx = feature_index(lay, features)
    if fit.inputs is not None and fit.inputs != observation_inputs(lay):
        raise ValueError(f"the fit weighs observation entries {fit.inputs} of another layout; "
                         f"this env's are {observation_inputs(lay)}")
    inputs = fit.inputs if fit.inputs is not None else _lookahead_inputs(lay)
    if fit.weights.shape != (3, len(inputs[0])):
        raise ValueError(f"feed-forward weights have shape {fit.weights.shape}; its inputs "
                         f"need (3, {len(inputs[0])})")
    pos = {int(j): p for p, j in enumerate(idx)}
    unseen = sorted({int(j) for ins in inputs for j in ins} - set(pos))
    if unseen:
        raise ValueError(f"the fit weighs observation entries {unseen}, which an actor with "
                         f"features={features!r} does not see")
    weight = np.zeros((3, len(idx)))
    for k in range(3):
        for m, j in enumerate(inputs[k]):
            weight[k, pos[int(j)]] = fit.weights[k, m]
    for lin in actor_mean_layers(model):
        if tuple(lin.weight.shape) != weight.shape:
            raise ValueError(f"the actor's output layer takes {lin.weight.shape[1]} inputs, "
                             f"not the {len(idx)} features: the least-squares initialisation "
                             "needs a linear actor (actor_net [])")
        with th.no_grad():
            lin.weight.copy_(th.as_tensor(weight, dtype=lin.weight.dtype))
            lin.bias.zero_()
