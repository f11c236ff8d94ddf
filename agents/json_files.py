"""The agents' JSON records (``agent.json``, ``linear.json``, ``run.json``, ...), written whole.

They are written by the project's one JSON writer,
:func:`ztt_env.files.write_json_atomic` (numpy values as plain ones).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ztt_env.files import json_plain, write_json_atomic

__all__ = ["write_json", "as_json"]


def write_json(path: str | Path, doc: Any) -> None:
    """Write ``doc`` as indented JSON to ``path``, atomically (numpy values as plain ones).

    Parameters
    ----------
    path : str or Path
        The file; replaced only once the new content is complete.
    doc : dict or list
        JSON-serialisable, but for numpy scalars and arrays.
    """
    write_json_atomic(path, doc)


def as_json(doc: Any) -> Any:
    """Return ``doc`` as it reads back from a JSON file (tuples as lists, numpy as plain)."""
    return json.loads(json.dumps(doc, default=json_plain))
