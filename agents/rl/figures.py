"""The validation curve of a training run, as a figure (``validation.png``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["plot_validation", "LOG_SCALE_SPAN"]

#: Above this ratio of the largest to the smallest score the axis is logarithmic: a
#: checkpoint far off would flatten the others to a line.
LOG_SCALE_SPAN = 10.0


def plot_validation(history: list[dict[str, Any]], groups: list[str], path: Path) -> None:
    """Draw each group's score and the selection score over the env steps into ``path``.

    Parameters
    ----------
    history : list of dict
        The validation entries (``steps``, ``score`` and one score per group).
    groups : list of str
        The validation groups (:attr:`agents.validation.Validator.groups`).
    path : Path
        The PNG file; nothing is written without matplotlib or without entries.
    """
    try:
        import matplotlib  # HEAVY: about 0.5 s to import; only this figure needs it

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    if not history:
        return
    steps = [h["steps"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for key, style in [*((g, "-o") for g in groups), ("score", "-k")]:
        ax.plot(steps, [h[key] for h in history], style, ms=3, label=key)
    ax.axhline(1.0, color="grey", lw=0.8, ls="--")
    values = [h[g] for h in history for g in [*groups, "score"] if h[g] > 0]
    if values and max(values) / min(values) > LOG_SCALE_SPAN:
        ax.set_yscale("log")
    ax.set_xlabel("env steps")
    ax.set_ylabel("true RMSE / base (validation)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
