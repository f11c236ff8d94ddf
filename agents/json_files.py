"""The agents' JSON records (``agent.json``, ``linear.json``, ``run.json``, ...), written whole."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ztt_env.files import write_text_atomic

__all__ = ["write_json", "as_json"]


def _plain(x: Any) -> Any:
    """Return a numpy scalar or array as the Python value JSON takes."""
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON-serialisable")


def write_json(path: str | Path, doc: Any) -> None:
    """Write ``doc`` as indented JSON to ``path``, atomically (numpy values as plain ones).

    Parameters
    ----------
    path : str or Path
        The file; replaced only once the new content is complete.
    doc : dict or list
        JSON-serialisable, but for numpy scalars and arrays.
    """
    write_text_atomic(Path(path), json.dumps(doc, indent=2, default=_plain) + "\n")


def as_json(doc: Any) -> Any:
    """Return ``doc`` as it reads back from a JSON file (tuples as lists, numpy as plain)."""
    return json.loads(json.dumps(doc, default=_plain))
