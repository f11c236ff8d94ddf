"""Closed-loop runs of a residual agent on a fixed reference, as the baselines' runners give.

The agent acts on the native vector env (one sub-env per plant); the residual it
applied, held over each decimation window, is then replayed through
:func:`baselines.simulate`, so an agent's run is a
:class:`baselines.ClosedLoopResult` like any controller's (the replay is the
same arithmetic as the env's step, sample for sample; a test checks it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from agents.config import AgentConfig
from agents.env_settings import env_kwargs
from agents.layout import env_layout
from baselines import BatchResult, ClosedLoopResult, Controller, simulate, simulate_batch
from ztt_env.envs import ZTTStageVectorEnv
from ztt_env.loop.closed_loop import DEFAULT_GUARD
from ztt_env.params import StageParams
from ztt_env.plant.rng import seed_states
from ztt_env.references import Reference
from ztt_env.validation import check_keys

__all__ = ["replay_env", "agent_residuals", "simulate_agent", "simulate_agent_batch",
           "POLICY_ENV_KWARGS", "TRAINING_ONLY_ENV_KWARGS", "policy_env_kwargs",
           "policy_residuals", "simulate_policy_batch"]

#: Env keyword arguments that shape a policy's closed loop, so a policy runs with the
#: ones it was trained with: its bound, its rate and its lookahead.
POLICY_ENV_KWARGS: tuple[str, ...] = ("residual_scale", "control_decimation", "lookahead")
#: Env keyword arguments of training only (the curves, plants and reward): accepted in a
#: policy's ``env_kwargs`` and not used, as the runs set the reference, plant and noise.
TRAINING_ONLY_ENV_KWARGS: tuple[str, ...] = (
    "reference", "reference_split", "reference_options", "episode_duration", "plant_params",
    "randomize", "reward_weights", "action_penalty", "reward_pose", "error_bound")


def _check_plants(params: Any, seeds: Any) -> tuple[list[Any], list[int]]:
    if params is None or isinstance(params, StageParams):
        plist = [StageParams() if params is None else params]
    else:
        plist = list(params)
    slist = [int(seeds)] * len(plist) if isinstance(seeds, (int, np.integer)) else list(seeds)
    if len(plist) == 1 and len(slist) > 1:
        plist = plist * len(slist)
    if len(plist) != len(slist) or not plist:
        raise ValueError(f"got {len(plist)} plants and {len(slist)} seeds; give one seed per "
                         "plant (or one of either)")
    for s in slist:
        if isinstance(s, bool) or s < 0:
            raise ValueError(f"seed={s!r} must be an integer >= 0")
    return plist, [int(s) for s in slist]


def replay_env(config: AgentConfig, env_settings: dict[str, Any], refs: list[Reference],
               plants: list[StageParams], seeds: list[int]) -> ZTTStageVectorEnv:
    """Return a reset native vector env whose run ``i`` is ``baselines.simulate``'s.

    Sub-env ``i`` runs ``refs[i]`` on ``plants[i]`` with the sensor-noise
    stream of ``simulate(seed=seeds[i])`` and the closed loop's divergence
    guard as its error bound, so that residuals applied through it replay
    exactly through ``simulate(residual=...)``.

    Parameters
    ----------
    config : AgentConfig
        Base controller, ``control_decimation``, lookahead and the other env settings.
    env_settings : dict
        ``residual_scale`` (3,) [effort units] and ``reward_weights`` (3,).
    refs, plants, seeds : list
        Per run, the reference, the ``StageParams`` and the noise seed (equal lengths).

    Returns
    -------
    ztt_env.envs.ZTTStageVectorEnv
    """
    kw = env_kwargs(config, env_settings, reference=refs[0], randomize=None,
                    error_bound=DEFAULT_GUARD)
    kw.pop("reference_options", None)
    kw.pop("episode_duration", None)
    return _replay_env(kw, refs, plants, seeds)


def _replay_env(kw: dict[str, Any], refs: list[Reference], plants: list[StageParams],
                seeds: list[int]) -> ZTTStageVectorEnv:
    """:func:`replay_env` of the env keyword arguments ``kw`` (the guard as error bound)."""
    n = len(refs)
    env = ZTTStageVectorEnv(n, **kw)
    if n == 1:  # the env takes one value, not a list of one
        env.reset(seed=0, options={"plant_params": plants[0]})
    else:
        env.reset(seed=0, options={"reference": refs, "plant_params": plants})
    for i in range(n):  # run i with the noise stream of simulate(seed=seeds[i])
        env.task.batch.reset_one(i, seed_state=seed_states([seeds[i]])[0])
    return env


def agent_residuals(agent: Any, reference: Reference | Sequence[Reference],
                    params: StageParams | Sequence[StageParams] | None = None,
                    seeds: int | Sequence[int] = 0, *, ended: list[bool] | None = None,
                    progress: Callable[[float], None] | None = None) -> list[np.ndarray]:
    """Run the agent on each (reference, plant, noise seed) at once; return its residuals.

    Parameters
    ----------
    agent : agents.rl.agent.ResidualAgent
        Or any object with its ``act``, ``config``, ``env_settings``,
        ``residual_scale`` and ``check_env_layout``.
    reference : Reference or sequence of Reference
        One reference for every run, or one per run.
    params : StageParams or sequence of StageParams, optional
        One plant for every run, or one per run (default the nominal plant).
    seeds : int or sequence of int
        Sensor-noise seed per run (``baselines.simulate(seed=...)``'s).
    ended : list, optional
        If given, receives per run whether the env terminated it (its error
        bound or a probe out of range) before the reference's end, after
        which the residual is 0 and a replay through ``simulate`` runs on
        with the base alone.
    progress : callable, optional
        Called now and then with the fraction of agent steps done, in [0, 1].

    Returns
    -------
    list of numpy.ndarray, each shape (n_steps, 3)
        Per run, the residual effort per plant sample of its reference
        [effort units] (0 after an early end).
    """
    plist, slist = _check_plants(params, seeds)
    refs = list(reference) if isinstance(reference, (list, tuple)) else [reference]
    if len(plist) == 1 and len(refs) > 1:
        plist, slist = plist * len(refs), slist * len(refs)
    if len(refs) == 1:
        refs = refs * len(plist)
    if len(refs) != len(plist):
        raise ValueError(f"got {len(refs)} references for {len(plist)} runs; give one or one "
                         "per run")
    env = replay_env(agent.config, agent.env_settings, refs, plist, slist)
    agent.check_env_layout(env_layout(env))
    return _residuals(env, agent.act, np.asarray(agent.residual_scale), refs, ended, progress)


#: Agent steps between two calls of a rollout's ``progress``.
PROGRESS_EVERY = 200


def _residuals(env: ZTTStageVectorEnv, act: Any, scale: np.ndarray, refs: list[Reference],
               ended: list[bool] | None,
               progress: Callable[[float], None] | None = None) -> list[np.ndarray]:
    """Step ``env`` with ``act(obs)`` (one call per agent step for every run); the residuals."""
    n = len(refs)
    task = env.task
    obs = task.observe()
    decim = task.decim
    lengths = np.array([r.n_steps for r in refs])
    n_agent = -(-int(lengths.max()) // decim)
    res = np.zeros((n, n_agent, 3))
    live = np.ones(n, dtype=bool)
    stopped = np.zeros(n, dtype=bool)  # terminated (not truncated at the reference's end)
    for j in range(n_agent):
        a = np.clip(act(obs), -1.0, 1.0)
        a[~live] = 0.0
        res[:, j] = a * scale
        obs, _, term, trunc, _ = env.step(a)
        stopped |= live & term
        live &= ~(term | trunc)
        if not live.any():
            break
        if progress is not None and j % PROGRESS_EVERY == PROGRESS_EVERY - 1:
            progress((j + 1) / n_agent)
    env.close()
    if ended is not None:
        ended[:] = [bool(x) for x in stopped]
    return [np.repeat(res[i, :-(-int(lengths[i]) // decim)], decim, axis=0)[:lengths[i]]
            for i in range(n)]


def simulate_agent(agent: Any, reference: Reference, params: StageParams | None = None,
                   seed: int = 0) -> ClosedLoopResult:
    """One closed-loop run of the agent over its base controller.

    Parameters
    ----------
    agent : agents.rl.agent.ResidualAgent or agents.linear.agent.LinearAgent
    reference : ztt_env.references.Reference
    params : StageParams, optional
        The plant (default nominal).
    seed : int
        Sensor-noise seed, as :func:`baselines.simulate`'s.

    Returns
    -------
    baselines.ClosedLoopResult
        ``controller`` is the agent's name (e.g. ``"smc_ndo+sac"``).
    """
    p = StageParams() if params is None else params
    if not hasattr(agent, "act"):  # a law of the compiled loop (agents.linear.agent)
        return simulate(reference, agent.controller(p.dt), p, seed=seed)
    res = agent_residuals(agent, reference, p, [seed])[0]
    out = simulate(reference, agent.controller(p.dt), p, seed=seed, residual=res)
    return dataclasses.replace(out, controller=agent.name)


def simulate_agent_batch(agent: Any, reference: Reference | Sequence[Reference],
                         params: StageParams | Sequence[StageParams] | None = None,
                         seeds: int | Sequence[int] = 0, *,
                         progress: Callable[[float], None] | None = None) -> BatchResult:
    """Run the agent on many plants (one vector env); return the metrics only.

    Parameters
    ----------
    agent : agents.rl.agent.ResidualAgent or agents.linear.agent.LinearAgent
    reference : Reference or sequence of Reference
        One for every run or one per run.
    params : StageParams or sequence of StageParams, optional
    seeds : int or sequence of int
        Noise seed per run.
    progress : callable, optional
        As :func:`agent_residuals` (a compiled law's batch runs in one call: not called).

    Returns
    -------
    baselines.BatchResult
        As :func:`baselines.simulate_batch` returns for a controller (SI units).
    """
    refs, plist, slist = _runs(reference, params, seeds)
    if not hasattr(agent, "act"):  # a law of the compiled loop: one batch per reference
        return _compiled_batch(agent, refs, plist, slist)
    res = agent_residuals(agent, refs, plist, slist, progress=progress)
    return _replayed(agent.controller, refs, plist, slist, res)


def _runs(reference: Any, params: Any, seeds: Any
          ) -> tuple[list[Reference], list[StageParams], list[int]]:
    """Return the per-run references, plants and seeds (one of each given, or one per run)."""
    plist, slist = _check_plants(params, seeds)
    refs = list(reference) if isinstance(reference, (list, tuple)) else [reference]
    if len(plist) == 1 and len(refs) > 1:
        plist, slist = plist * len(refs), slist * len(refs)
    refs = refs * len(plist) if len(refs) == 1 else refs
    if len(refs) != len(plist):
        raise ValueError(f"got {len(refs)} references for {len(plist)} runs; give one or one "
                         "per run")
    return refs, plist, slist


def _replayed(controller: Any, refs: list[Reference], plist: list[StageParams],
              slist: list[int], res: list[np.ndarray]) -> BatchResult:
    """Replay residuals through :func:`baselines.simulate` over ``controller(dt)``; metrics."""
    ms = []
    for i, (p, s) in enumerate(zip(plist, slist, strict=True)):
        r = simulate(refs[i], controller(p.dt), p, seed=s, residual=res[i])
        ms.append((r.metrics, r.diverged))
    m = [x[0] for x in ms]
    return BatchResult(
        rmse_measured=np.array([x.rmse_measured for x in m]),
        rmse_true=np.array([x.rmse_true for x in m]),
        max_error_measured=np.array([x.max_error_measured for x in m]),
        max_error_true=np.array([x.max_error_true for x in m]),
        effort_rms=np.array([x.effort_rms for x in m]),
        effort_max=np.array([x.effort_max for x in m]),
        saturation_count=np.array([x.saturation_count for x in m], dtype=np.int64),
        probe_out_count=np.array([x.probe_out_count for x in m], dtype=np.int64),
        diverged=np.array([x[1] for x in ms]),
    )


def _compiled_batch(agent: Any, refs: list[Reference], plants: list[StageParams],
                    seeds: list[int]) -> BatchResult:
    """:func:`simulate_agent_batch` of an agent whose whole policy is a compiled controller."""
    ctrl = agent.controller(plants[0].dt)
    groups: dict[int, list[int]] = {}  # runs of one reference object share a batch
    for i, r in enumerate(refs):
        groups.setdefault(id(r), []).append(i)
    parts: dict[int, Any] = {}
    for idx in groups.values():
        b = simulate_batch(refs[idx[0]], ctrl, [plants[i] for i in idx],
                           seeds=[seeds[i] for i in idx])
        for j, i in enumerate(idx):
            parts[i] = (b, j)
    fields = [f for f in BatchResult.__dataclass_fields__]
    return BatchResult(**{f: np.array([getattr(parts[i][0], f)[parts[i][1]]
                                       for i in range(len(refs))]) for f in fields})


def policy_env_kwargs(base_controller: Controller,
                      env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Return the env keyword arguments a policy's runs use, checked.

    Parameters
    ----------
    base_controller : baselines.Controller
        The base the policy's residual is added to.
    env_kwargs : dict, optional
        The keyword arguments of ``ZTTStage-v2`` the policy was trained with:
        :data:`POLICY_ENV_KWARGS` are used (absent: the env's defaults for the
        base), :data:`TRAINING_ONLY_ENV_KWARGS` are accepted and not used.

    Returns
    -------
    dict
        ``base_controller`` and the given :data:`POLICY_ENV_KWARGS`.

    Raises
    ------
    ValueError
        An unknown key, or ``base_controller`` among them.
    """
    kw = dict(env_kwargs or {})
    if "base_controller" in kw:
        raise ValueError("env_kwargs: give the base controller as base_controller=, not in "
                         "env_kwargs")
    check_keys(kw, POLICY_ENV_KWARGS + TRAINING_ONLY_ENV_KWARGS, "env keyword argument(s)")
    out = {k: kw[k] for k in POLICY_ENV_KWARGS if k in kw}
    return {"base_controller": base_controller, **out}


def _checked_policy(policy: Any, n: int) -> Any:
    """Wrap ``policy`` so that each call returns finite actions of shape (n, 3)."""
    def act(obs: np.ndarray) -> np.ndarray:
        a = np.asarray(policy(obs), dtype=float)
        if a.shape != (n, 3) or not np.all(np.isfinite(a)):
            raise ValueError(f"the policy returned actions of shape {a.shape} for observations "
                             f"of shape {obs.shape}; expected finite actions of shape ({n}, 3)")
        return a
    return act


def policy_residuals(policy: Any, base_controller: Controller, reference: Any,
                     params: Any = None, seeds: Any = 0, *,
                     env_kwargs: dict[str, Any] | None = None,
                     ended: list[bool] | None = None,
                     progress: Callable[[float], None] | None = None) -> list[np.ndarray]:
    """Run a policy ``obs -> action`` on each (reference, plant, noise seed); its residuals.

    Every run is a sub-env of one native vector env; ``policy`` is called once
    per agent step with the observations of all runs.

    Parameters
    ----------
    policy : callable
        ``obs`` (n_runs, obs_dim) float32 -> actions (n_runs, 3) in [-1, 1]
        (clipped), the observation and action of ``ZTTStage-v2``.
    base_controller : baselines.Controller
    reference, params, seeds
        As :func:`agent_residuals`.
    env_kwargs : dict, optional
        The env's keyword arguments the policy was trained with
        (:func:`policy_env_kwargs`).
    ended, progress : optional
        As :func:`agent_residuals`.

    Returns
    -------
    list of numpy.ndarray, each shape (n_steps, 3)
        Per run, the residual effort per plant sample [effort units].
    """
    refs, plist, slist = _runs(reference, params, seeds)
    kw = policy_env_kwargs(base_controller, env_kwargs)
    env = _replay_env({**kw, "reference": refs[0], "randomize": None,
                       "error_bound": DEFAULT_GUARD}, refs, plist, slist)
    scale = np.asarray(env.task.cfg.residual_scale)
    return _residuals(env, _checked_policy(policy, len(refs)), scale, refs, ended, progress)


def simulate_policy_batch(policy: Any, base_controller: Controller, reference: Any,
                          params: Any = None, seeds: Any = 0, *,
                          env_kwargs: dict[str, Any] | None = None,
                          progress: Callable[[float], None] | None = None) -> BatchResult:
    """Run a policy over its base on many runs (one vector env); return the metrics only.

    The residuals of :func:`policy_residuals` are replayed through
    :func:`baselines.simulate` over ``base_controller``, as an agent's are
    (:func:`simulate_agent_batch`), so the metrics are those a controller's
    run reports.

    Parameters
    ----------
    policy : callable
        ``obs`` (n_runs, obs_dim) -> actions (n_runs, 3) in [-1, 1].
    base_controller : baselines.Controller
    reference : Reference or sequence of Reference
        One for every run or one per run.
    params : StageParams or sequence of StageParams, optional
    seeds : int or sequence of int
        Noise seed per run.
    env_kwargs : dict, optional
        :func:`policy_env_kwargs`.
    progress : callable, optional
        As :func:`agent_residuals`.

    Returns
    -------
    baselines.BatchResult
        SI units.
    """
    refs, plist, slist = _runs(reference, params, seeds)
    res = policy_residuals(policy, base_controller, refs, plist, slist, env_kwargs=env_kwargs,
                           progress=progress)
    return _replayed(lambda dt: base_controller, refs, plist, slist, res)
