"""Point numba's on-disk cache at a directory keyed by the compiled sources.

numba's ``cache=True`` checks only the timestamp of the file that defines a
kernel. Our kernels inline functions and index constants from other files
(``plant/packing.py``, ``plant/kernel.py``, ``baselines/kernels.py``, ...), so
after an edit or a ``git pull`` that touches only such a file, a cached kernel
would run the *old* code, silently. Keying the cache directory by a hash of
every module of the packages that define kernels (``ztt_env`` and
``baselines``, read as files, not imported) makes any source change start a
fresh cache. A ``NUMBA_CACHE_DIR`` set by the user is left alone.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["configure_numba_cache"]

_PACKAGES = ("ztt_env", "baselines")


def _source_hash(root: Path) -> str:
    h = hashlib.sha256()
    for pkg in _PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def configure_numba_cache() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` to ``<cache>/ztt/numba/<source hash>`` unless already set.

    ``<cache>`` is ``$XDG_CACHE_HOME`` or ``~/.cache`` (the temp directory if
    that is not writable). Must run before the kernel modules are imported.

    Returns
    -------
    str or None
        The directory used, or None if the user had set ``NUMBA_CACHE_DIR``.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    key = _source_hash(Path(__file__).resolve().parent.parent)
    try:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        target = base / "ztt" / "numba" / key
        target.mkdir(parents=True, exist_ok=True)
    except (OSError, RuntimeError, KeyError):  # no writable home (or none at all)
        target = Path(tempfile.gettempdir()) / "ztt-numba" / key
        target.mkdir(parents=True, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(target)
    if "numba" in sys.modules:  # imported before us: its config was read already
        sys.modules["numba"].config.CACHE_DIR = str(target)
    return str(target)
