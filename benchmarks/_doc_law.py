"""The control law of docs/extending.md, imported from the page (shared by the benchmarks)."""

from __future__ import annotations

import importlib
import re
import sys
import tempfile
from pathlib import Path
from types import ModuleType

__all__ = ["doc_law_module"]

_DOC = Path(__file__).resolve().parents[1] / "docs" / "extending.md"
#: A Python block of a docs page that is a module file: ```python file=NAME.py
FILE_BLOCK = re.compile(r"^```python file=(\w+)\.py[ \t]*\n(.*?)^```[ \t]*$", re.M | re.S)


def doc_law_module() -> ModuleType:
    """Write the page's module block into a temporary directory and import it.

    Returns
    -------
    module
        The law module of docs/extending.md (its controller class included).

    Raises
    ------
    ImportError
        If the page has no such block (or this tree cannot run it).
    """
    m = FILE_BLOCK.search(_DOC.read_text(encoding="utf-8")) if _DOC.exists() else None
    if m is None:
        raise ImportError(f"{_DOC} has no ```python file=NAME.py block")
    where = Path(tempfile.mkdtemp(prefix="ztt-doc-law-"))
    (where / f"{m.group(1)}.py").write_text(m.group(2), encoding="utf-8")
    sys.path.insert(0, str(where))
    return importlib.import_module(m.group(1))
