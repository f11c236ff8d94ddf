"""A numba cache locator for this project's kernels only, keyed by every kernel source.

numba's ``cache=True`` checks only the file that defines a kernel. Our kernels
inline functions and index constants from other files (``plant/packing.py``,
``plant/kernel.py``, ``loop/kernels.py``, ...), so after an edit or a
``git pull`` that touches only such a file, a cached kernel would run the
*old* code, silently. The locator here puts the cache of every function
defined in the ``ztt_env`` and ``baselines`` packages in a directory keyed by
a hash of all their modules (read as files, not imported), so any source
change starts a fresh cache.

It is scoped: it is registered first in numba's list of cache locators
(``numba.core.caching.CacheImpl._locator_classes``) and
answers only for files inside those two packages; every other function in
the process is cached where numba would put it anyway. Neither
``NUMBA_CACHE_DIR`` nor numba's configuration is changed. When the user has
set ``NUMBA_CACHE_DIR``, our kernels go under it (``$NUMBA_CACHE_DIR/ztt/<key>``),
still keyed.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from numba.core import caching

__all__ = ["ZTTCacheLocator", "cache_dir", "generated_dir", "install_cache_locator",
           "has_compiled_kernels"]

_PACKAGES = ("ztt_env", "baselines")
_ROOT = Path(__file__).resolve().parent.parent


def _source_hash(root: Path) -> str:
    h = hashlib.sha256()
    for pkg in _PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


_KEY: str | None = None


def cache_dir() -> Path:
    """Return the directory that holds this project's compiled kernels.

    ``$NUMBA_CACHE_DIR/ztt/<key>`` if the user set ``NUMBA_CACHE_DIR``, else
    ``<cache>/ztt/numba/<key>`` with ``<cache>`` = ``$XDG_CACHE_HOME`` or
    ``~/.cache`` (either: the temp directory if it is not writable); ``<key>`` is
    the hash of every ``ztt_env`` and ``baselines`` source file.
    """
    global _KEY
    if _KEY is None:
        _KEY = _source_hash(_ROOT)
    user = os.environ.get("NUMBA_CACHE_DIR")
    try:
        if user:
            target = Path(user) / "ztt" / _KEY
        else:
            base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
            target = base / "ztt" / "numba" / _KEY
        target.mkdir(parents=True, exist_ok=True)
    except (OSError, RuntimeError, KeyError):  # not writable (or no home at all)
        target = Path(tempfile.gettempdir()) / "ztt-numba" / _KEY
    return target


def generated_dir() -> Path:
    """Return the directory of the generated loop modules, ``cache_dir() / "laws"``.

    :mod:`ztt_env.loop.codegen` writes there the closed loop built for each
    law; their compiled kernels are cached beside them, under the same key.
    """
    target = cache_dir() / "laws"
    target.mkdir(parents=True, exist_ok=True)
    return target


def has_compiled_kernels() -> bool:
    """Whether :func:`cache_dir` holds compiled kernels (False: the first run compiles them)."""
    try:
        return any(cache_dir().rglob("*.nbi"))
    except OSError:
        return False


def _ours(py_file: str) -> bool:
    path = Path(py_file).resolve()
    try:
        rel = path.relative_to(_ROOT)
    except ValueError:  # a generated loop module (ztt_env.loop.codegen) is ours too
        return path.parent == generated_dir().resolve()
    return len(rel.parts) > 1 and rel.parts[0] in _PACKAGES


class ZTTCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """numba cache locator for functions defined in ``ztt_env`` or ``baselines``.

    Every other function gets ``None`` from :meth:`from_function`, so numba
    falls through to its own locators for it.
    """

    def __init__(self, py_func, py_file: str) -> None:  # noqa: ANN001 - numba's signature
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        sub = self.get_suitable_cache_subpath(py_file)
        self._cache_path = str(cache_dir() / sub)

    def get_cache_path(self) -> str:
        """Return the directory of this function's cache files."""
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file: str):  # noqa: ANN001, ANN206 - numba's API
        """Return a locator for a function of this project, else None."""
        if not _ours(py_file):
            return None
        return super().from_function(py_func, py_file)


def install_cache_locator() -> None:
    """Put :class:`ZTTCacheLocator` first in numba's locator list (once).

    Must run before the kernel modules are imported (numba picks a function's
    locator when it is decorated).
    """
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # renamed in numba 0.61
    classes = impl._locator_classes
    if ZTTCacheLocator not in classes:
        classes.insert(0, ZTTCacheLocator)
