"""Writing files so that an interrupted run never leaves a half-written one.

The one atomic writer of the project: agents, tuning and the experiments all use
:func:`write_text_atomic`, and for a JSON file :func:`write_json_atomic`.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_text_atomic", "write_json_atomic", "json_plain"]


def _umask() -> int:
    """Return the process umask without changing it where the system allows.

    Linux shows it in ``/proc/self/status``; elsewhere it is read by setting
    and restoring it (a short window in which another thread's new file would
    get the wrong mode).
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename; return the path.

    Parameters
    ----------
    path : str or Path
        The file to write. Its parent directory is created if needed.
    text : str
        The whole content (written as UTF-8).

    Returns
    -------
    Path
        ``path`` as a :class:`~pathlib.Path`.

    Notes
    -----
    A reader (or a Ctrl-C) sees either the old file or the whole new one. The
    temporary file sits next to ``path`` (same file system, so the rename is
    atomic), is removed if anything fails, and the result gets the ordinary mode
    of a new file, ``0o666 & ~umask`` (not the ``0o600`` of ``mkstemp``).
    """
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=out.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, out)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return out


def json_plain(x: Any) -> Any:
    """Return a numpy scalar or array as the Python value JSON takes (``json``'s ``default``).

    Raises
    ------
    TypeError
        For anything else that JSON cannot take.
    """
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON-serialisable")


def write_json_atomic(path: str | Path, doc: Any, *, allow_nan: bool = True) -> Path:
    """Write ``doc`` as indented JSON (and a final newline) atomically; return the path.

    Parameters
    ----------
    path : str or Path
        The file (:func:`write_text_atomic`).
    doc : dict or list
        JSON-serialisable, but for numpy scalars and arrays (:func:`json_plain`).
    allow_nan : bool
        Write NaN and infinities as ``NaN`` / ``Infinity`` (else raise a ``ValueError``).
    """
    text = json.dumps(doc, indent=2, default=json_plain, allow_nan=allow_nan) + "\n"
    return write_text_atomic(path, text)
