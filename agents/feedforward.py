"""Least-squares feed-forward: the linear residual actor fitted before reinforcement learning.

With ``--features reference`` and a linear actor, the residual of axis ``k``
is ``s_k · squash(w_k · φ_k)``: a feed-forward filter of the reference
lookahead ``φ_k`` (its ``n`` samples relative to now, as the env observes
them). Such a residual depends on the reference alone, so the closed loop's
true-pose error is, to first order, the base's error plus a sum of the
closed loop's responses to each feature column. That makes the best weights
on a set of training curves a least-squares problem, solved here directly
instead of by a critic's gradient:

1. On ``n_curves`` ``random`` curves of the train split (docs/model.md §7;
   with ``curves="bands"`` a curve in each speed band of
   :data:`ztt_env.protocol.SPEED_BANDS` in turn), on training plants and
   with sensor noise, run the base alone, then once per
   feature column with that column as the residual (``baselines.simulate``,
   ``residual=``); the differences are the regressors.
2. Solve the ridge least-squares problem for the weights [effort units per
   unit feature] that minimise the true-pose error, each curve and axis
   weighted by ``1 / e_base²`` (its error relative to the base, as the §7
   score counts it).
3. The bound: unless given, :func:`agents.envs.default_bound`
   (:data:`agents.envs.BOUND_FACTOR` times the env's per-base default; the
   largest residual the fit asks for on the training curves is recorded as
   ``peak``).
4. Gauss-Newton steps through the squashing function (``tanh`` for SAC and
   TD3, ``clip`` for PPO) and the plant's nonlinearities (hysteresis, the SMC
   boundary layer), from closed-loop runs at the current weights, each step
   kept only if it lowers the objective.

The fitted weights are loaded into the actor mean's output layer
(:func:`load_feedforward`); the learner then trains from there. Everything
here uses training curves and training plants only; the validation curves
judge the result.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.config import AgentConfig

__all__ = ["FeedforwardFit", "lookahead_features", "fit_feedforward", "load_feedforward",
           "INIT_CURVES", "INIT_ITERS"]

#: Default number of training curves (and plants) of the fit.
INIT_CURVES = 48
#: Default number of Gauss-Newton steps after the linear fit.
INIT_ITERS = 6


@dataclass
class FeedforwardFit:
    """A least-squares feed-forward (see the module docstring).

    Attributes
    ----------
    weights : numpy.ndarray, shape (3, n_lookahead)
        Pre-squash weights per axis and lookahead sample (residual of axis k
        = ``scale[k] · squash(weights[k] · φ_k)``).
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
    """

    weights: np.ndarray
    scale: np.ndarray
    squash: str
    peak: np.ndarray
    ratio: list[list[float]] = field(default_factory=list)
    n_curves: int = 0
    seed: int = 0
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-serialisable record."""
        return {"weights": self.weights.tolist(), "scale": self.scale.tolist(),
                "squash": self.squash, "peak": self.peak.tolist(), "ratio": self.ratio,
                "n_curves": self.n_curves, "seed": self.seed, "wall_s": self.wall_s}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeedforwardFit:
        """Rebuild from :meth:`to_dict`'s output."""
        return cls(weights=np.asarray(data["weights"], dtype=float),
                   scale=np.asarray(data["scale"], dtype=float), squash=str(data["squash"]),
                   peak=np.asarray(data["peak"], dtype=float), ratio=list(data["ratio"]),
                   n_curves=int(data["n_curves"]), seed=int(data["seed"]),
                   wall_s=float(data["wall_s"]))


def lookahead_features(reference: Any, lookahead: tuple[int, int],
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
    from ztt_env.envs.task_kernel import _AMP

    n_la, spacing = (int(x) for x in lookahead)
    dec = int(control_decimation)
    pos = np.asarray(reference.pos, dtype=np.float64)
    n = pos.shape[0]
    ks = np.arange(0, n, dec)
    feats = np.empty((len(ks), 3, n_la))
    for m in range(1, n_la + 1):
        idx = np.minimum(ks + m * spacing * dec, n - 1)
        feats[:, :, m - 1] = (pos[idx] - pos[ks]) / _AMP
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
        from agents.envs import training_curves
        from ztt_env.params import StageParams
        from ztt_env.protocol import reference_seeds, training_plants

        seeds = reference_seeds("train", n_curves, seed=seed)
        self.refs = training_curves(cfg, seeds)
        self.plants = (training_plants(n_curves, seed=seed) if cfg.randomize
                       else [StageParams()] * n_curves)
        self.noise = list(range(n_curves))
        self.ctrl = cfg.controller()
        self.feats = [lookahead_features(r, cfg.lookahead, cfg.control_decimation)
                      for r in self.refs]
        self.base = [self.error(i, None) for i in range(n_curves)]
        for i, e in enumerate(self.base):
            if not np.all(np.isfinite(e)):
                raise ValueError(f"the base controller diverged on training curve {i} (reference "
                                 f"seed {int(seeds[i])}): a feed-forward cannot be fitted on "
                                 "it; use init 'zero' (--init zero)")
        # each curve and axis counts by its error relative to the base's
        self.weight = [1.0 / np.maximum(np.mean(e * e, axis=0), 1e-300) / len(e)
                       for e in self.base]

    def error(self, i: int, residual: np.ndarray | None) -> np.ndarray:
        """True-pose error over the metric window of curve ``i`` (n, 3) [SI]; inf if diverged."""
        from baselines import simulate

        ref = self.refs[i]
        res = simulate(ref, self.ctrl, self.plants[i], seed=self.noise[i], residual=residual)
        e = (res.q_true - ref.pos)[ref.metric_start:]
        return np.full_like(e, np.inf) if res.diverged else e

    def ratio(self, errors: list[np.ndarray]) -> np.ndarray:
        """Per axis, ``sqrt(mean over curves of mean(e²) / mean(e_base²))``, shape (3,)."""
        return np.sqrt(np.mean([np.sum(e * e * w, axis=0) for e, w in
                                zip(errors, self.weight, strict=True)], axis=0))


def _solve(curves: _Curves, errors: list[np.ndarray], columns: list[list[np.ndarray]],
           ridge: float) -> np.ndarray:
    """Ridge least squares: the step ``x`` minimising ``Σ w |e + Σ_j x_j Δe_j|²``."""
    n_par = len(columns[0])
    ata = np.zeros((n_par, n_par))
    atb = np.zeros(n_par)
    used = 0
    for e, cols, w in zip(errors, columns, curves.weight, strict=True):
        if not (np.all(np.isfinite(e)) and all(np.all(np.isfinite(c)) for c in cols)):
            continue  # a run diverged: no linear information on this curve
        used += 1
        a = np.stack([c * np.sqrt(w) for c in cols], axis=-1).reshape(-1, n_par)
        b = (e * np.sqrt(w)).reshape(-1)
        ata += a.T @ a
        atb += a.T @ b
    if used == 0:
        return np.zeros(n_par)
    lam = ridge * max(float(np.trace(ata)) / n_par, 1e-300)
    return np.linalg.solve(ata + lam * np.eye(n_par), -atb)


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


def fit_feedforward(cfg: AgentConfig, *, scale: Any = None, squash: str = "tanh",
                    n_curves: int = INIT_CURVES, iters: int = INIT_ITERS,
                    ridge: float = 1e-4,
                    seed: int | None = None,
                    log: Callable[[str], None] | None = None) -> FeedforwardFit:
    """Fit the least-squares feed-forward of ``cfg`` on training curves.

    Parameters
    ----------
    cfg : AgentConfig
        Base controller, curves (``episode_duration``, ``reference_options``,
        ``randomize``), ``lookahead`` and ``control_decimation``.
    scale : array_like of 3 float, optional
        The bound [effort units], finite and > 0; None:
        :func:`agents.envs.default_bound`.
    squash : {"tanh", "clip"}
        The actor's squashing function (SAC, TD3: tanh; PPO: clip).
    n_curves : int
        Training curves (and plants), >= 1.
    iters : int
        Gauss-Newton steps through the squash, >= 0.
    ridge : float
        Ridge weight relative to the mean diagonal of the normal matrix, >= 0.
    seed : int, optional
        Seed of the curves' and plants' draw (default ``cfg.seed``).
    log : callable, optional
        Receives a line per step.

    Returns
    -------
    FeedforwardFit
    """
    from ztt_env.validation import check_choice, check_int

    check_choice("squash", squash, ("tanh", "clip"))
    n_curves = check_int("n_curves", n_curves, lo=1)
    iters = check_int("iters", iters, lo=0)
    if not (np.isfinite(ridge) and ridge >= 0):
        raise ValueError(f"ridge={ridge!r} must be a finite number >= 0")
    n_la = int(cfg.lookahead[0])
    if n_la < 1:
        raise ValueError(f"lookahead={tuple(cfg.lookahead)!r}: the least-squares feed-forward "
                         "needs at least 1 lookahead sample; use init 'zero' (--init zero)")
    if scale is not None:
        from ztt_env.validation import check_per_axis

        s = np.asarray(check_per_axis("scale", scale))  # [effort units]
    t0 = time.perf_counter()
    seed = cfg.seed if seed is None else int(seed)
    curves = _Curves(cfg, n_curves, seed)
    say = log or (lambda line: None)
    ratios = [curves.ratio(curves.base).tolist()]

    # 1. linear least squares, no squash; the columns are the responses to residuals of
    # the size of the env's default bound (a residual far below it would drown in the
    # ADC's quantisation and the SMC boundary layer's response to it)
    from agents.envs import default_bound

    s0 = np.asarray(default_bound(cfg.replace(init="zero")), dtype=float)  # the env's default
    zero = [np.zeros_like(f[:, :, 0]) for f in curves.feats]
    cols = [_columns(curves, i, curves.base[i], zero[i], np.broadcast_to(s0, zero[i].shape))
            for i in range(n_curves)]
    w_eff = s0[:, None] * _solve(curves, curves.base, cols, ridge).reshape(3, n_la)
    if scale is None:
        s = np.asarray(default_bound(cfg.replace(init="lstsq")), dtype=float)
    w = w_eff / s[:, None]

    def run(weights: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        errs, resid, gains = [], [], []
        for i, f in enumerate(curves.feats):
            val, der = _squash(np.einsum("tkm,km->tk", f, weights), squash)
            resid.append(s * val)
            gains.append(s * der)
            errs.append(curves.error(i, resid[-1]))
        return errs, resid, gains

    errs, resid, gains = run(w)
    best = curves.ratio(errs)
    ratios.append(best.tolist())
    say(f"feed-forward: linear fit, bound {np.round(s, 4).tolist()} effort units, error "
        f"{np.round(best, 3).tolist()} of the base on {n_curves} training curves")
    # 2. Gauss-Newton steps through the squash and the plant's nonlinearities
    for it in range(iters):
        cols = [_columns(curves, i, errs[i], resid[i], gains[i]) for i in range(n_curves)]
        step = _solve(curves, errs, cols, ridge).reshape(3, n_la)
        for frac in (1.0, 0.5, 0.25):
            trial = run(w + frac * step)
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


def load_feedforward(model: Any, fit: FeedforwardFit, lay: dict[str, Any],
                     features: str) -> None:
    """Set the actor mean's output layer of ``model`` to the feed-forward ``fit``.

    Parameters
    ----------
    model : stable_baselines3 SAC, TD3 or PPO
        A learner with a linear actor (``actor_net: []``) over ``features``.
    fit : FeedforwardFit
    lay : dict
        The env's observation layout (:func:`agents.features.layout`).
    features : {"all", "reference"}
        The observation entries the policy sees.

    Raises
    ------
    ValueError
        The actor is not linear in the observation.
    """
    import torch as th
    from stable_baselines3 import PPO

    from agents.features import feature_index
    from agents.residual import _mean_layer as mean_layer

    want = "clip" if isinstance(model, PPO) else "tanh"
    if fit.squash != want:
        raise ValueError(f"the fit was made through {fit.squash!r}, but this learner's actor "
                         f"squashes with {want!r}")
    idx = feature_index(lay, features)
    n_la = int(lay["lookahead"][0])
    start = int(feature_index(lay, "reference")[0])  # the lookahead's first entry
    if fit.weights.shape != (3, n_la):
        raise ValueError(f"feed-forward weights have shape {fit.weights.shape}; the layout's "
                         f"lookahead needs (3, {n_la})")
    weight = np.zeros((3, len(idx)))
    pos = {int(j): p for p, j in enumerate(idx)}
    for k in range(3):
        for m in range(n_la):
            weight[k, pos[start + 3 * m + k]] = fit.weights[k, m]
    for lin in mean_layer(model):
        if tuple(lin.weight.shape) != weight.shape:
            raise ValueError(f"the actor's output layer takes {lin.weight.shape[1]} inputs, "
                             f"not the {len(idx)} features: the least-squares initialisation "
                             "needs a linear actor (actor_net [])")
        with th.no_grad():
            lin.weight.copy_(th.as_tensor(weight, dtype=lin.weight.dtype))
            lin.bias.zero_()
