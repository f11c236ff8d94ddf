"""``scoreboard.png``: the whole scoreboard as one heat map (needs matplotlib).

Rows are the entries, columns reference × speed × plant set. A cell's colour
is log10 of its ratio to SMC-NDO with the paper's gains (mean over the axes):
blue below 1 (better than the paper's SMC-NDO), red above. Each cell is
annotated with the ratio; a hatched cell is at the sensor-noise floor (its
noise-free true-pose RMSE is below :data:`~ztt.scoreboard.NOISE_FLOOR_RATIO`
of the noisy one, so most of its error is the sensor's); a grey cell holds a
divergence; an empty one did not run.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_figure"]

_PLANT_LABEL = {"nominal": "nom", "test": "test"}


def _columns(data: dict[str, Any]) -> list[tuple[str, float, str]]:
    refs = data["protocol"]["references"]
    cols = list(dict.fromkeys((c["reference"], c["speed"], c["plants"]) for c in data["cells"]))
    order = {"nominal": 0, "test": 1}
    cols.sort(key=lambda k: (refs.index(k[0]) if k[0] in refs else len(refs), k[1],
                             order[k[2]]))
    return cols


def _text(r: float) -> str:
    """Format the ratio in at most three significant digits (``0.46``, ``1.0``, ``12``)."""
    if r >= 10:
        return f"{r:.0f}"
    return f"{r:.2f}" if r < 1 else f"{r:.1f}"


def write_figure(data: dict[str, Any], path: str | Path) -> Path:
    """Draw the scoreboard heat map of ``data`` (``scoreboard.json`` content) into ``path``.

    Parameters
    ----------
    data : dict
        From :func:`ztt.scoreboard.run_scoreboard`.
    path : str or Path
        PNG file to write.

    Returns
    -------
    Path
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    path = Path(path)
    names = [e["name"] for e in data["entries"]]
    cols = _columns(data)
    cell = {(c["entry"], c["reference"], c["speed"], c["plants"]): c for c in data["cells"]}
    val = np.full((len(names), max(len(cols), 1)), np.nan)
    for i, nm in enumerate(names):
        for j, k in enumerate(cols):
            c = cell.get((nm, *k))
            if c is not None and c["ratio_mean"] is not None and not c["diverged"]:
                val[i, j] = math.log10(max(c["ratio_mean"], 1e-12))
    finite = val[np.isfinite(val)]
    lim = float(np.clip(np.max(np.abs(finite)) if finite.size else 1.0, 0.5, 2.0))
    w = max(6.0, 1.6 + 0.62 * len(cols))
    h = 2.3 + 0.42 * len(names)
    fig, ax = plt.subplots(figsize=(w, h))
    cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="white")
    im = ax.imshow(np.ma.masked_invalid(val), cmap=cmap, vmin=-lim, vmax=lim, aspect="auto")
    for i, nm in enumerate(names):
        for j, k in enumerate(cols):
            c = cell.get((nm, *k))
            if c is None:
                continue
            if c["diverged"] or c["ratio_mean"] is None:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, color="0.55"))
                ax.text(j, i, f"div {c['diverged']}" if c["diverged"] else "—", ha="center",
                        va="center", fontsize=7, color="white")
                continue
            if c["noise_floor"]:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///",
                                       edgecolor="0.35", lw=0))
            dark = abs(val[i, j]) > 0.6 * lim
            ax.text(j, i, _text(c["ratio_mean"]), ha="center", va="center", fontsize=7,
                    color="white" if dark else "black")
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_xticks(range(len(cols)), [f"×{k[1]:g} {_PLANT_LABEL[k[2]]}" for k in cols],
                  rotation=90, fontsize=7)
    # reference names over their column groups
    refs = list(dict.fromkeys(k[0] for k in cols))
    for r in refs:
        js = [j for j, k in enumerate(cols) if k[0] == r]
        ax.text((js[0] + js[-1]) / 2, -0.55, r, ha="center", va="bottom", fontsize=9)
        if js[0] > 0:
            ax.axvline(js[0] - 0.5, color="k", lw=1.2)
    ax.set_xlim(-0.5, max(len(cols), 1) - 0.5)
    ax.set_ylim(len(names) - 0.5, -0.5)
    title = ("true-pose RMSE / SMC-NDO with the paper's gains, mean over the axes\n"
             "(blue: lower; hatched: at the sensor-noise floor; grey: diverged)")
    if data["protocol"]["quick"]:
        title += "\nQUICK RUN: numbers not comparable"
    if not data["complete"]:
        title += "\nINCOMPLETE (interrupted)"
    fig.suptitle(title, fontsize=9, y=1 - 0.12 / h)
    cb = fig.colorbar(im, ax=ax, fraction=0.03, pad=0.01)
    ticks = [t for t in (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
             if -lim <= math.log10(t) <= lim]
    cb.set_ticks([math.log10(t) for t in ticks], labels=[f"{t:g}" for t in ticks])
    cb.set_label("ratio (log scale)", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    n_title = title.count("\n") + 1
    fig.subplots_adjust(left=min(0.3, 1.3 / w), right=0.93, bottom=0.9 / h,
                        top=1 - (0.45 + 0.17 * n_title) / h)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
