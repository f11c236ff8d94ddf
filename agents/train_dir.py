"""The files ``ztt train`` writes into its directory, and clearing them for ``--force``.

One directory holds one agent: a linear one (``linear.json``) or an SB3 one
(``agent.json``, ``model.zip`` and the run's record, checkpoint, validation
curve and TensorBoard logs; :mod:`agents.rl.runs`). A new run with
``--force`` removes every file either kind writes, so that no file of an
earlier agent stays beside the new one (:func:`agents.store.load_agent` reads
``linear.json`` first). Files ``ztt train`` does not write are left alone.
"""

from __future__ import annotations

import shutil
from pathlib import Path

__all__ = ["TRAIN_FILES", "TRAIN_DIRS", "train_outputs", "clear_train_outputs"]

#: Files a run of ``ztt train`` writes at the top of its directory (either kind of agent;
#: ``model.tmp.zip`` is the SB3 model while it is written).
TRAIN_FILES: tuple[str, ...] = ("linear.json", "agent.json", "model.zip", "model.tmp.zip",
                                "run.json", "validation.json", "validation.png")
#: Directories a run writes: the SB3 learner's checkpoint and TensorBoard's logs.
TRAIN_DIRS: tuple[str, ...] = ("checkpoint", "tb")


def train_outputs(out: str | Path) -> list[Path]:
    """Return the files and directories of ``ztt train`` present in ``out``, sorted."""
    d = Path(out)
    found = [d / n for n in TRAIN_FILES if (d / n).is_file()]
    found += [d / n for n in TRAIN_DIRS if (d / n).is_dir()]
    return sorted(found)


def clear_train_outputs(out: str | Path) -> list[Path]:
    """Remove what ``ztt train`` wrote in ``out`` (:data:`TRAIN_FILES`, :data:`TRAIN_DIRS`).

    Parameters
    ----------
    out : str or Path
        A run's directory; other files in it are kept.

    Returns
    -------
    list of Path
        What was removed.
    """
    removed = train_outputs(out)
    for p in removed:
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()
    return removed
