"""``ztt bench --agent PATH``: residual agents as extra tracking rows beside their base.

An agent row is run on the same references, speed and noise seeds as the
controller rows (:func:`agents.rollout.simulate_agent` for the figure seed,
:func:`agents.rollout.simulate_agent_batch` for the seed spread). It is not a
row of the paper's Table 3: its cells sit beside its base controller's row
(ratio agent / base of the true and measured RMSE) and never enter the
paper-acceptance checks or the per-row paper counts
(:mod:`ztt.experiments.acceptance` reads the ``tracking`` block only; agent
rows live in ``tracking_agents``).

``agents``, stable-baselines3 and torch are imported only here and only when
an agent is given (inside the functions: agents pulls torch, and ``ztt bench``
without ``--agent`` runs on the core install).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np

from ztt.experiments.closed_loop_tests import TrackingRun, run_tracking_seeds
from ztt.extras import install_text
from ztt_env import StageParams
from ztt_env.paper import AXES, CONTROLLER_KEYS
from ztt_env.references import Reference
from ztt_env.traces import decimate

__all__ = ["RL_EXTRA", "check_agent_paths", "load_bench_agents", "agent_tracking",
           "base_row_matches", "vs_base"]

#: The optional extra that ``--agent`` needs, and the modules it provides.
RL_EXTRA = ("rl", ("stable_baselines3", "torch"))


def check_agent_paths(paths: list[str]) -> None:
    """Fail in one line, before any import of torch or any run, on a bad ``--agent``.

    Parameters
    ----------
    paths : list of str
        Agent directories (``agent.json`` + ``model.zip``) or ``"default"``.

    Raises
    ------
    ValueError
        The ``rl`` extra is not installed, or a path is not an agent directory.
    """
    extra, modules = RL_EXTRA
    for p in paths:
        if str(p) == "default":
            from agents.store import default_agent_path  # agents: only when an agent is given

            d = default_agent_path()
            if not d.is_dir():
                raise ValueError(f"--agent default: no shipped agent in {str(d)!r}")
        else:
            d = Path(p)
            if d.is_file() and d.name in ("agent.json", "model.zip", "linear.json"):
                d = d.parent
            if not d.is_dir():
                raise ValueError(f"--agent {str(p)!r} not found (give a directory saved by "
                                 "`ztt train`, or 'default')")
        if (d / "linear.json").is_file():
            continue  # a linear residual agent runs compiled, without the rl extra
        for name in ("agent.json", "model.zip"):
            if not (d / name).is_file():
                raise ValueError(f"--agent {str(p)!r}: missing {name} (or linear.json) in "
                                 f"{str(d)!r}")
        missing = [m for m in modules if importlib.util.find_spec(m) is None]
        if missing:
            raise ValueError(f"--agent {str(p)!r} is an SB3 agent and needs the '{extra}' "
                             f"extra ({', '.join(missing)} not installed); "
                             f"{install_text(extra)}")


def load_bench_agents(paths: list[str]) -> list[tuple[str, str, Any]]:
    """Load the agents of ``--agent``; return ``(label, path, agent)`` per agent.

    The label is the agent's name (e.g. ``"smc_ndo+sac"``), with ``#2``, ``#3``
    appended when two agents share it.

    Raises
    ------
    ValueError
        As :func:`check_agent_paths`, or an agent :func:`agents.store.load_agent` refuses.
    """
    check_agent_paths(paths)
    from agents.store import load_agent  # agents: only when an agent is given

    out: list[tuple[str, str, Any]] = []
    for p in paths:
        agent = load_agent(p)
        label, k = agent.name, 2
        while any(label == x[0] for x in out):
            label, k = f"{agent.name}#{k}", k + 1
        out.append((label, str(p), agent))
    return out


def agent_tracking(agent: Any, reference: Reference, params: StageParams,
                   seeds: list[int]) -> tuple[TrackingRun, Any]:
    """Run an agent as ``ztt bench`` runs a controller row.

    Parameters
    ----------
    agent : agents.rl.agent.ResidualAgent
    reference : Reference
    params : StageParams
    seeds : list of int
        Noise seeds; ``seeds[0]`` gives the traces.

    Returns
    -------
    TrackingRun
        The figure seed's run (decimated traces, SI).
    baselines.BatchResult
        Per-seed metrics, arrays ``(len(seeds), 3)`` in SI.
    """
    from agents.rollout import simulate_agent, simulate_agent_batch  # as load_bench_agents

    r = simulate_agent(agent, reference, params, seed=seeds[0])
    sl = decimate(reference.n_steps)
    run = TrackingRun(metrics=r.metrics, diverged=bool(r.diverged), t=r.t[sl].copy(),
                      ref=reference.pos[sl].copy(), q_meas=r.q_meas[sl].copy(),
                      err_meas=r.error_measured[sl].copy(),
                      t_scored=float(r.t[reference.metric_start]))
    return run, simulate_agent_batch(agent, reference, params, seeds=list(seeds))


def base_row_matches(agent: Any, controllers: list[str], gains: dict[str, Any]) -> str | None:
    """Return the bench row key (e.g. ``"SMC-NDO"``) that is this agent's base, or None.

    A row matches if it is the agent's base controller with the same gains
    (the paper's Table 2 on both sides, or equal gain sets); an agent over a
    fitted linear law (``base_law``) matches none.
    """
    base = agent.config.base
    if base not in controllers or getattr(agent.config, "base_law", None) is not None:
        return None  # an agent over a fitted law has that law as its base, not a bench row
    return CONTROLLER_KEYS[base] if agent.config.gains == gains.get(base) else None


def base_entry_batch(agent: Any, reference: Reference, params: StageParams,
                     seeds: list[int]) -> Any:
    """Run the agent's base controller alone (its own gains) on ``seeds``; metrics only."""
    return run_tracking_seeds(reference, agent.controller(params.dt), params, seeds)


def vs_base(agent_entry: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    """Return the ratios agent / base per axis of the mean true and measured RMSE.

    Parameters
    ----------
    agent_entry, base : dict
        Tracking cells (``rmse_true``, ``rmse_measured`` per axis, display units).

    Returns
    -------
    dict
        ``{"rmse_true": {axis: ratio}, "rmse_measured": {...}, "mean_true": r}``;
        ``mean_true`` is the mean over the axes of the true-pose ratio (below
        1: the agent lowers its base's error).
    """
    out: dict[str, Any] = {}
    for k in ("rmse_true", "rmse_measured"):
        out[k] = {ax: (agent_entry[k][ax] / base[k][ax] if base[k][ax] > 0 else float("nan"))
                  for ax in AXES}
    out["mean_true"] = float(np.mean([out["rmse_true"][ax] for ax in AXES]))
    return out
