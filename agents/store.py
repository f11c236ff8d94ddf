"""Agents on disk: the shipped default, and :func:`load_agent`, which reads either kind.

A directory of ``ztt train`` holds a linear residual agent (``linear.json``,
:mod:`agents.linear.agent`, run in the compiled loop without torch) or an SB3
agent (``agent.json`` and ``model.zip``, :mod:`agents.rl.agent`). Loading a
linear agent imports neither torch nor stable-baselines3; an SB3 agent's
module, which imports both, is reached through the package's lazy names
(``agents/__init__.py``) only when such an agent is loaded.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import agents
from agents.linear.agent import LINEAR_FILE, LinearAgent, load_linear_agent

if TYPE_CHECKING:  # the annotation only: agents.rl.agent imports torch
    from agents.rl.agent import ResidualAgent

__all__ = ["default_agent_path", "load_agent"]


def default_agent_path() -> Path:
    """Return the directory of the shipped default agent (``agents/data/default``)."""
    return Path(__file__).resolve().parent / "data" / "default"


def load_agent(path: str | Path) -> LinearAgent | ResidualAgent:
    """Load an agent: a directory of ``ztt train``, or ``"default"`` (the shipped one).

    A directory with ``linear.json`` holds a linear residual law
    (:class:`agents.linear.agent.LinearAgent`); one with ``agent.json`` and
    ``model.zip`` an SB3 agent (:class:`agents.rl.agent.ResidualAgent`, which
    needs the ``rl`` extra). A file inside the directory stands for it.

    Parameters
    ----------
    path : str or Path
        The directory, one of its files, or ``"default"``.

    Returns
    -------
    agents.linear.agent.LinearAgent or agents.rl.agent.ResidualAgent

    Raises
    ------
    ValueError
        A missing directory or file, an unreadable record, or an observation
        layout that does not match the one its config builds.
    """
    d = default_agent_path() if str(path) == "default" else Path(path)
    if d.is_file():
        d = d.parent
    if not d.is_dir():
        raise ValueError(f"agent {str(path)!r} not found (give a directory of `ztt train` "
                         "or 'default')")
    if (d / LINEAR_FILE).is_file():
        return load_linear_agent(d)
    return agents.load_sb3_agent(d, str(path))  # imports agents.rl.agent: torch and SB3
