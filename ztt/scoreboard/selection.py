"""The entries of a run from what was asked for: selectors, gains files, agents, ILC."""

from __future__ import annotations

from collections.abc import Sequence

from ztt.scoreboard.agent_entries import agent_entries
from ztt.scoreboard.entries import (
    BASELINES,
    Entry,
    MissingDefaultError,
    baseline_entry,
    own_controllers,
    tuned_entries,
)
from ztt.scoreboard.ilc_entry import (
    DEFAULT_ILC_BASE,
    ILC_SPEEDS,
    ILC_TRIALS,
    check_ilc_args,
    ilc_entry,
)
from ztt.scoreboard.twin_entry import twin_entry


def default_entries(selectors: Sequence[str], gains: Sequence[str], agents: Sequence[str], *,
                    explicit: bool, ilc_base: str = DEFAULT_ILC_BASE,
                    ilc_trials: int = ILC_TRIALS, quick: bool = False,
                    ilc_speeds: Sequence[float] | None = ILC_SPEEDS,
                    notes: list[str] | None = None,
                    agent_names: Sequence[str] | None = None) -> list[Entry]:
    """Build the entries of a run.

    Parameters
    ----------
    selectors : sequence of str
        From :func:`parse_entries` (baseline names, ``tuned``, ``agent``, ``ilc``).
    gains, agents : sequence of str
        ``--gains`` and ``--agent`` values; none given: ``"default"``.
    explicit : bool
        The selectors were asked for (``--entries``). Then a missing default
        (no shipped gains file, no ``rl`` extra, no ILC module) is an error,
        except ILC, which is skipped with a note; otherwise each is skipped
        with a note.
    ilc_base, ilc_trials, quick, ilc_speeds :
        See :func:`ilc_entry` (``quick``: the run is ``--quick``; ``ilc_speeds``:
        the speeds the ILC entry runs at, None: every speed of the run).
    notes : list, optional
        Receives one line per skipped entry.
    agent_names : sequence of str, optional
        ``--name`` values: the agents' row names, one per ``--agent``
        (:func:`~ztt.scoreboard.agent_entries.agent_entries`).

    Returns
    -------
    list of Entry
        Baselines, tuned, agents, ILC, in that order.

    Raises
    ------
    ValueError
        ``--gains`` / ``--agent`` given while ``--entries`` excludes their kind,
        or an error of :func:`tuned_entries` / :func:`agent_entries`.
    """
    notes = [] if notes is None else notes
    if "ilc" in selectors:
        check_ilc_args(ilc_base, ilc_trials)
    if gains and "tuned" not in selectors:
        raise ValueError("--gains given but --entries has no 'tuned'")
    if agents and "agent" not in selectors:
        raise ValueError("--agent given but --entries has no 'agent'")
    if agent_names and not agents:
        raise ValueError("--name given without --agent; allowed: one --name per --agent")
    out = [baseline_entry(s) for s in selectors if s in BASELINES or s in own_controllers()]
    if "tuned" in selectors:
        try:
            out += tuned_entries(list(gains) or ["default"], [e.name for e in out])
        except MissingDefaultError as exc:
            if explicit or gains:
                raise
            notes.append(f"tuned: skipped ({exc})")
    if "agent" in selectors:
        if agents or explicit:
            out += agent_entries(list(agents) or ["default"], [e.name for e in out],
                                 names=agent_names)
        else:
            try:
                out += agent_entries(["default"], [e.name for e in out])
            except ValueError as exc:
                notes.append(f"agent: skipped ({exc})")
    if "ilc" in selectors:
        try:
            out.append(ilc_entry(ilc_base, ilc_trials, quick=quick, speeds=ilc_speeds))
        except MissingDefaultError as exc:
            notes.append(str(exc))
    if "twin" in selectors:  # at the ILC entry's speeds (x1 behind the same flag)
        try:
            out.append(twin_entry(quick=quick, speeds=ilc_speeds))
        except MissingDefaultError as exc:
            notes.append(str(exc))
    if not out:
        raise ValueError("--entries: nothing to run" + (f" ({'; '.join(notes)})" if notes
                                                        else ""))
    return out

