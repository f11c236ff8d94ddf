"""Scoreboard entries of residual agents (``--agent``) and of your own policy.

Both run through :mod:`agents.rollout`, imported when they run (it pulls
torch for an SB3 agent).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines import Controller, make_controller
from ztt.experiments.agent_rows import check_agent_paths
from ztt.scoreboard.entries import BASELINES, Entry, unique_name
from ztt_env import StageParams
from ztt_env.references import Reference


class _AgentRunner:
    """Run a residual agent (:func:`agents.rollout.simulate_agent_batch`)."""

    #: It calls ``progress`` with the fraction of its agent steps done.
    reports_progress = True

    def __init__(self, agent: Any) -> None:
        self.agent = agent
        #: A linear agent's law runs in the compiled loop, at the controllers' speed.
        self.compiled = getattr(agent, "law", None) is not None

    def __call__(self, references: Sequence[Reference], plants: Sequence[StageParams],
                 seeds: Sequence[int], progress: Callable[[float], None] | None = None) -> Any:
        from agents.rollout import simulate_agent_batch

        return simulate_agent_batch(self.agent, list(references), list(plants),
                                    [int(s) for s in seeds], progress=progress)


def agent_label(spec: str, agent_name: str) -> str:
    """Return the row name of the agent of ``--agent spec``: its directory's name.

    The shipped agent (``"default"``) keeps its own name (e.g. ``smc_ndo+linear``),
    so a directory of yours never reads as the shipped agent.
    """
    if str(spec) == "default":
        return agent_name
    path = Path(spec)
    return path.name or path.resolve().name


def agent_entries(specs: Sequence[str], taken: Sequence[str] = (),
                  names: Sequence[str] | None = None) -> list[Entry]:
    """Load the agents of ``--agent`` specs (imports agents, SB3 and torch).

    Parameters
    ----------
    specs : sequence of str
        Agent directories (``ztt train``'s ``--out``) or ``"default"``.
    taken : sequence of str
        Names already used.
    names : sequence of str, optional
        The rows' names (``--name``), one per spec; None: :func:`agent_label`.

    Returns
    -------
    list of Entry
        Named after the directory (the shipped agent: after the agent, e.g.
        ``smc_ndo+linear``) or ``names``, with its base controller and gains;
        the record's ``agent`` is the agent's own label.

    Raises
    ------
    ValueError
        The ``rl`` extra is missing, a directory is not an agent's, the agent
        cannot be loaded (the message names ``--agent``), or ``names`` is not
        one non-empty name per spec (the message names ``--name``).
    """
    if names is not None and (len(names) != len(specs) or not all(str(n).strip()
                                                                  for n in names)):
        raise ValueError(f"--name: {len(names)} name(s) for {len(specs)} --agent; allowed: "
                         "one non-empty --name per --agent, in order")
    check_agent_paths(list(specs))
    from agents.store import load_agent

    out: list[Entry] = []
    taken_names = list(taken)
    for k, spec in enumerate(specs):
        try:
            agent = load_agent(spec)
        except ValueError as exc:
            raise ValueError(f"--agent: {exc}") from None
        cfg = agent.config
        label = agent_label(spec, agent.name) if names is None else str(names[k]).strip()
        e = Entry(name=unique_name(label, taken_names), kind="agent", controller=cfg.base,
                  gains=None if cfg.gains is None else dict(cfg.gains),
                  gains_file=cfg.gains_file, agent_dir=str(spec), runner=_AgentRunner(agent),
                  batch_runs=True, agent=agent.name)
        taken_names.append(e.name)
        out.append(e)
    return out


class _PolicyRunner:
    """Run a policy ``obs -> action`` over its base (``agents.rollout.simulate_policy_batch``)."""

    #: It calls ``progress`` with the fraction of its agent steps done.
    reports_progress = True

    def __init__(self, act: Callable[[np.ndarray], Any], base: Controller,
                 env_kwargs: dict[str, Any]) -> None:
        self.act, self.base, self.env_kwargs = act, base, env_kwargs

    def __call__(self, references: Sequence[Reference], plants: Sequence[StageParams],
                 seeds: Sequence[int], progress: Callable[[float], None] | None = None) -> Any:
        from agents.rollout import simulate_policy_batch  # agents: in a function, as below

        return simulate_policy_batch(self.act, self.base, list(references), list(plants),
                                     [int(s) for s in seeds], env_kwargs=self.env_kwargs,
                                     progress=progress)


def _json_value(v: Any) -> Any:
    """``v`` as JSON holds it (tuples and arrays as lists, numbers as floats)."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_json_value(x) for x in v]
    if isinstance(v, (np.integer, np.floating)):
        return v.item()
    return v


def policy_entry(policy: Any, *, name: str, base_controller: str = "smc_ndo",
                 gains: Mapping[str, Any] | None = None,
                 env_kwargs: Mapping[str, Any] | None = None) -> Entry:
    """Return a scoreboard entry of your own policy over its base controller.

    The policy acts on ``ZTTStage-v2``'s observation and its action (times
    ``residual_scale``) is added to the base's effort, as in training. Each
    runner call steps every run of the cells it is given in one native vector
    env, with one policy call per agent step for all of them; the residuals
    it applied are replayed through :func:`baselines.simulate`, as an agent's
    are, so its cells are comparable with every other entry's.

    Parameters
    ----------
    policy : callable or SB3 model
        ``obs`` (n_envs, obs_dim) float32 -> actions (n_envs, 3) in [-1, 1]
        (clipped); or an object with SB3's ``predict(obs, deterministic=True)``
        (a trained SAC, TD3 or PPO model), whose deterministic action is used.
    name : str
        The entry's label (unique within a run).
    base_controller : {"pid", "smc", "smc_ndo"}
        The base the policy was trained over.
    gains : mapping, optional
        The base's gains (None: the paper's Table 2).
    env_kwargs : mapping, optional
        The keyword arguments of ``gym.make("ztt_env:ZTTStage-v2", ...)`` the
        policy was trained with: ``residual_scale``, ``control_decimation``
        and ``lookahead`` are used (absent: the env's defaults); the training
        curves, plants and reward (``reference_options``, ``randomize``,
        ``reward_weights``, ...) are accepted and not used.

    Returns
    -------
    Entry
        Kind ``"agent"``; its ``scoreboard.json`` record holds ``policy``:
        ``source`` (``"callable"`` or ``"sb3"``), ``type`` (the function's or
        the object's class's qualified name) and ``env_kwargs``.
        :func:`base_entries` gives its base as an entry of its own.

    Raises
    ------
    ValueError
        A policy that is neither callable nor has ``predict``, an unknown base,
        bad gains or an unknown env keyword argument.
    """
    from agents.rollout import policy_env_kwargs  # ztt imports agents in its functions

    if base_controller not in BASELINES:
        raise ValueError(f"unknown base controller {base_controller!r}; allowed: "
                         f"{', '.join(BASELINES)}")
    if hasattr(policy, "predict"):  # an SB3 model: its deterministic action
        source = "sb3"

        def act(obs: np.ndarray) -> Any:
            return policy.predict(obs, deterministic=True)[0]
    elif callable(policy):
        source, act = "callable", policy
    else:
        raise ValueError(f"policy {type(policy).__name__!r} is neither callable (obs -> "
                         "action) nor an SB3 model (predict)")
    base = make_controller(base_controller, dict(gains) if gains else None)
    kw = policy_env_kwargs(base, dict(env_kwargs or {}))
    kw.pop("base_controller")
    t = policy if hasattr(policy, "__qualname__") else type(policy)  # a function, or a class's
    record = {"source": source, "type": f"{t.__module__}.{t.__qualname__}",
              "env_kwargs": {k: _json_value(v) for k, v in kw.items()}}
    return Entry(name=name, kind="agent", controller=base_controller,
                 gains=None if gains is None else dict(gains),
                 runner=_PolicyRunner(act, base, kw), batch_runs=True, policy=record)

