"""The results of ``ztt bench`` (:class:`BenchOutcome`): what the report and the figures read."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ztt.experiments.closed_loop_tests import (
    HysteresisRun,
    OpenLoopHysteresis,
    ResolutionRun,
    TrackingRun,
)
from ztt.experiments.sysid import SysidResult

__all__ = ["BenchOutcome"]


@dataclass
class BenchOutcome:
    """Results of :func:`run_bench`.

    Attributes
    ----------
    data : dict
        The ``benchmark.json`` content.
    tracking : dict
        ``{reference: {controller key: TrackingRun}}`` (decimated traces).
    resolution : dict
        ``{controller key: ResolutionRun}``.
    hysteresis : dict
        ``{controller key: HysteresisRun}``.
    open_loop : OpenLoopHysteresis or None
    agent_tracking : dict
        ``{reference: {agent label: TrackingRun}}`` of ``--agent`` rows.
    sysid : SysidResult or None
    complete : bool
        False if the run was interrupted; ``data`` then holds what finished.
    """

    data: dict[str, Any]
    tracking: dict[str, dict[str, TrackingRun]] = field(default_factory=dict)
    resolution: dict[str, ResolutionRun] = field(default_factory=dict)
    hysteresis: dict[str, HysteresisRun] = field(default_factory=dict)
    open_loop: OpenLoopHysteresis | None = None
    sysid: SysidResult | None = None
    complete: bool = False
    agent_tracking: dict[str, dict[str, TrackingRun]] = field(default_factory=dict)
