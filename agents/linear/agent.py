"""A linear residual agent: a base controller with a fitted linear law, and its file.

The agent is one JSON file, ``linear.json``: the config, the law
(:class:`baselines.LinearResidual`: base name and gains, weights, bound,
lookahead) and the record of its fit and validation
(:func:`agents.linear.train.train_linear` writes it). The law is a
controller of the compiled loop (no torch), so running the agent costs what
its base costs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.config import AgentConfig, law_from_record
from agents.json_files import write_json
from baselines.linear_residual import LinearResidual
from ztt_env.params import DEFAULT_DT, DT_TOLERANCE

__all__ = ["LinearAgent", "LINEAR_FILE", "FORMAT", "save_linear_agent", "load_linear_agent",
           "law_from_dict", "lookahead_offsets"]

#: The file of a linear agent.
LINEAR_FILE = "linear.json"
#: Its format tag.
FORMAT = "ztt-linear-agent/1"


@dataclass
class LinearAgent:
    """A base controller with a fitted linear residual law.

    Attributes
    ----------
    law : LinearResidual
    config : AgentConfig
    record : dict
        The fit's and validation's record.
    """

    law: LinearResidual
    config: AgentConfig
    record: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """A short label, e.g. ``"smc_ndo+linear"``."""
        return self.law.name

    @property
    def residual_scale(self) -> tuple[float, float, float]:
        """Bound of the law's residual per axis [effort units]."""
        return tuple(float(x) for x in self.law.scale)  # type: ignore[return-value]

    def controller(self, dt: float = DEFAULT_DT) -> LinearResidual:
        """Return the law (a controller of the compiled loop)."""
        if abs(dt - self.law.dt) > DT_TOLERANCE:
            raise ValueError(f"the agent runs at dt={self.law.dt!r} s, not {dt!r} s")
        return self.law


def law_from_dict(data: dict[str, Any], config: AgentConfig) -> LinearResidual:
    """Rebuild a law from :meth:`baselines.LinearResidual.to_dict`, its base as recorded.

    The base is built from the name and gains the law records (the gains the
    law was fitted over), not from the config, whose gains may be left to
    defaults that have changed since.

    Parameters
    ----------
    data : dict
        The law's record: ``base``, ``gains`` (None: the base takes none),
        ``weights``, ``scale``, ``lookahead``, ``squash``, and optionally
        ``hysteresis`` and ``hysteresis_cutoff`` (absent: no hysteresis features).
    config : AgentConfig
        The agent's config; its base must be the law's.

    Raises
    ------
    ValueError
        If the law's base is not the config's, or on invalid gains or law.
    """
    if data["base"] != config.base:
        raise ValueError(f"the law's base {data['base']!r} is not the config's "
                         f"{config.base!r}")
    return law_from_record(data)


def save_linear_agent(directory: str | Path, agent: LinearAgent) -> Path:
    """Write ``agent`` as ``directory/linear.json`` (the directory created); return the file."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "config": agent.config.to_dict(), "law": agent.law.to_dict(),
           "record": agent.record}
    write_json(d / LINEAR_FILE, doc)
    return d / LINEAR_FILE


def load_linear_agent(directory: Path) -> LinearAgent:
    """Load ``directory/linear.json``.

    Raises
    ------
    ValueError
        An unreadable file or one of another format.
    """
    path = directory / LINEAR_FILE
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != FORMAT:
            raise ValueError(f"format {doc.get('format')!r}, not {FORMAT!r}")
        config = AgentConfig.from_dict(doc["config"])
        law = law_from_dict(doc["law"], config)
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"agent {str(directory)!r}: unreadable {LINEAR_FILE} ({exc})") from None
    return LinearAgent(law, config, doc.get("record", {}))


def lookahead_offsets(cfg: AgentConfig) -> tuple[int, ...]:
    """Return the config's lookahead as the law's offsets [plant samples]."""
    n_la, spacing = cfg.lookahead
    return tuple(int(m * spacing * cfg.control_decimation) for m in range(1, n_la + 1))
