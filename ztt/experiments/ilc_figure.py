"""``ilc_<reference>.png``: how the ILC entry's measured error falls, trial by trial.

One figure per reference, written beside ``scoreboard.png``: one panel per
axis (Z in µm, θx and θy in µrad), the measured-pose RMSE of each learning
trial on a log scale (trial 0 is the base alone), one colour per speed; a
solid line for the nominal plant, a dashed one for the mean over the test
plants. With several ILC entries the file names carry the entry's name.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from ztt_env.paper import AXES, AXIS_LABELS

__all__ = ["ilc_figure_names", "write_ilc_figures"]

_STYLE = {"nominal": "-", "test": "--"}


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "reference"


def _ilc_cells(data: dict[str, Any]) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """ILC cells that carry trials, by entry and reference, in the run's order."""
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for c in data["cells"]:
        rec = c.get("ilc")
        if rec is None or "trial_rmse_measured" not in rec:
            continue
        out.setdefault(c["entry"], {}).setdefault(c["reference"], []).append(c)
    return out


def ilc_figure_names(data: dict[str, Any]) -> list[str]:
    """Return the file names :func:`write_ilc_figures` writes for ``data``."""
    cells = _ilc_cells(data)
    many = len(cells) > 1
    return [f"ilc_{_slug(e) + '_' if many else ''}{_slug(r)}.png"
            for e, refs in cells.items() for r in refs]


def write_ilc_figures(data: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """Draw the per-trial figures of every ILC entry of ``data`` into ``out_dir``.

    Parameters
    ----------
    data : dict
        ``scoreboard.json`` content (:func:`ztt.scoreboard.run_scoreboard`).
    out_dir : str or Path
        Existing directory.

    Returns
    -------
    list of Path
        The PNG files written, in the order of :func:`ilc_figure_names` (none
        without ILC cells).
    """
    cells = _ilc_cells(data)
    if not cells:
        return []
    # matplotlib is the plot extra and slow to import: only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = iter(ilc_figure_names(data))
    base = {e["name"]: e for e in data["entries"]}
    files: list[Path] = []
    for entry, refs in cells.items():
        rec = base.get(entry, {})
        over = rec.get("ilc_base", "")
        for ref, cs in refs.items():
            speeds = sorted({c["speed"] for c in cs})
            colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, max(len(speeds), 1)))
            fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharex=True)
            for ax_i, (ax, a) in enumerate(zip(axes, AXES, strict=True)):
                for c in cs:
                    y = np.array([np.nan if v is None else v
                                  for v in c["ilc"]["trial_rmse_measured"][a]], dtype=float)
                    col = colours[speeds.index(c["speed"])]
                    ax.plot(np.arange(len(y)), y, _STYLE.get(c["plants"], ":"), color=col,
                            marker="o", ms=3,
                            label=(f"×{c['speed']:g}" if c["plants"] == "nominal" else None))
                ax.set_yscale("log")
                ax.set_title(AXIS_LABELS[a])
                ax.set_xlabel("trial (0 = base alone)")
                ax.grid(True, which="both", alpha=0.3)
                if ax_i == 0:
                    ax.set_ylabel("measured-pose RMSE")
            axes[-1].legend(title="speed (solid: nominal,\ndashed: test mean)", fontsize=8,
                            title_fontsize=8, loc="best")
            fig.suptitle(f"{entry} (base {over}) on {ref}: measured RMSE per trial"
                         + (" [quick run]" if data["protocol"].get("quick") else ""))
            fig.tight_layout()
            path = Path(out_dir) / next(names)
            fig.savefig(path, dpi=110)
            plt.close(fig)
            files.append(path)
    return files
