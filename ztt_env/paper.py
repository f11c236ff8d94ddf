"""The paper's published numbers, read from the copy shipped with the package.

The paper: Ghafarian et al., "Experimental System Identification and
Disturbance Observer-based Control for a Monolithic Zθxθy Precision
Positioning System". The file ``ztt_env/data/paper_results.json`` holds its
published numbers (a verbatim copy of the project's working file, which
``tests/test_plant.py`` compares it with wherever that file is present).
Nothing in the package retypes these numbers.
"""

from __future__ import annotations

import copy
import json
from functools import lru_cache
from importlib import resources
from typing import Any

__all__ = ["paper_results", "AXES", "AXIS_NAMES", "AXIS_LABELS", "CONTROLLER_KEYS"]

#: Cartesian axis names, in the order used by every ``(..., 3)`` array.
AXES: tuple[str, str, str] = ("Z", "theta_x", "theta_y")
#: The axes as tables and figures name them, by :data:`AXES` name.
AXIS_NAMES: dict[str, str] = {"Z": "Z", "theta_x": "θx", "theta_y": "θy"}
#: The axes with the display units (µm, µrad: ``ztt_env.metrics.DISPLAY_SCALE``), by name.
AXIS_LABELS: dict[str, str] = {a: f"{n} [{'µm' if a == 'Z' else 'µrad'}]"
                               for a, n in AXIS_NAMES.items()}

#: Controller names as the paper's Table 3 spells them, keyed by ztt's names.
CONTROLLER_KEYS: dict[str, str] = {"pid": "PID", "smc": "SMC", "smc_ndo": "SMC-NDO"}


@lru_cache(maxsize=1)
def _load() -> dict[str, Any]:
    text = resources.files("ztt_env").joinpath("data/paper_results.json").read_text("utf-8")
    return json.loads(text)


def paper_results() -> dict[str, Any]:
    """Return the paper's results as a nested dictionary (a fresh deep copy).

    Returns
    -------
    dict
        The content of ``paper_results.json``: Table 3 RMSEs (µm / µrad),
        hysteresis %, resolution, identified transfer functions, ``Jinv``,
        Table 2 gains, workspace and hardware facts.
    """
    return copy.deepcopy(_load())
