"""The one reader of gains files, and the shipped tuned gains (``--gains default``).

A gains file is JSON: an object keyed by controller (``"pid"``, ``"smc"``,
``"smc_ndo"``; the paper's spellings such as ``"SMC-NDO"`` are accepted),
each mapping gain names to a number or a list of three numbers (Z, θx, θy),
optionally under a top-level ``"gains"`` object (the ``gains.json`` that
``ztt tune`` writes, whose other keys are metadata). Every gain set is
validated by its gain class. Every error is one line that names the file.

``"default"`` in place of a path names the tuned SMC-NDO gains shipped in
the package (``baselines/data/smc_ndo_tuned.json``, made by ``ztt tune
smc_ndo``; the file records the exact command, the package version and the
validation score).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

from baselines import GAINS, SMCNDO, Gains

__all__ = ["DEFAULT_GAINS", "TUNED_SMC_NDO", "default_gains_path", "read_gains",
           "read_gains_file", "gains_file_metadata", "tuned_smc_ndo"]

#: The name that stands for the shipped tuned gains wherever a gains file is read.
DEFAULT_GAINS = "default"
#: The env's name (entry point of ``ztt.controllers``) of SMC-NDO with the shipped tuned gains.
TUNED_SMC_NDO = "tuned_smc_ndo"


def default_gains_path() -> Path:
    """Return the path of the shipped tuned SMC-NDO gains (``--gains default``)."""
    return Path(str(resources.files("baselines") / "data" / "smc_ndo_tuned.json"))


def _resolve(path: str | Path) -> Path:
    return default_gains_path() if str(path) == DEFAULT_GAINS else Path(path)


def _load(path: str | Path) -> tuple[Path, Any]:
    p = _resolve(path)
    if not p.is_file():
        raise ValueError(f"gains file {str(path)!r} does not exist")
    try:
        return p, json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"gains file {str(path)!r} is not valid JSON: "
                         f"{' '.join(str(exc).split())}") from None


def read_gains(path: str | Path) -> dict[str, Gains]:
    """Read every gain set of a gains file.

    Parameters
    ----------
    path : str or Path
        A gains file, or ``"default"`` (:data:`DEFAULT_GAINS`) for the
        shipped tuned SMC-NDO gains.

    Returns
    -------
    dict
        ``{controller name: Gains}`` with ztt's names (``"pid"``, ``"smc"``,
        ``"smc_ndo"``), in the file's order.

    Raises
    ------
    ValueError
        In one line naming the file: a missing or unreadable file, invalid
        JSON, no object keyed by controller, an unknown controller, or a gain
        that is unknown, not a number (or a list of three) or out of range.
    """
    _, data = _load(path)
    if isinstance(data, dict) and isinstance(data.get("gains"), dict):
        data = data["gains"]
    if not isinstance(data, dict) or not data:
        raise ValueError(f"gains file {str(path)!r} must hold a JSON object keyed by "
                         f"controller ({', '.join(sorted(GAINS))})")
    out: dict[str, Gains] = {}
    for raw, gains in data.items():
        key = str(raw).lower().replace("-", "_")
        if key not in GAINS:
            raise ValueError(f"gains file {str(path)!r}: unknown controller {raw!r}; "
                             f"allowed: {', '.join(sorted(GAINS))}")
        if not isinstance(gains, dict):
            raise ValueError(f"gains file {str(path)!r}: {raw!r} must map to an object of "
                             f"gains, got {gains!r}")
        for g, v in gains.items():
            vals = v if isinstance(v, list) and len(v) == 3 else [v]  # per axis: 3 numbers
            if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in vals):
                raise ValueError(f"gains file {str(path)!r}: {raw}.{g}={v!r} must be a number "
                                 "or a list of 3 numbers (Z, θx, θy)")
        try:
            out[key] = GAINS[key].from_dict(gains)
        except ValueError as exc:
            raise ValueError(f"gains file {str(path)!r}: {raw}: "
                             f"{' '.join(str(exc).split())}") from None
    return out


def read_gains_file(path: str | Path, controller: str | None = None) -> tuple[str, Gains]:
    """Read one controller's gains from a gains file.

    Parameters
    ----------
    path : str or Path
        A gains file, or ``"default"`` for the shipped tuned SMC-NDO gains.
    controller : str, optional
        The controller wanted (``"smc_ndo"``, ``"SMC-NDO"``, ...); default the
        only one the file holds.

    Returns
    -------
    name : str
        ztt's controller name (``"pid"``, ``"smc"`` or ``"smc_ndo"``).
    gains : Gains
        Its validated gains.

    Raises
    ------
    ValueError
        As :func:`read_gains`, or if the file has no gains for ``controller``
        (or, without ``controller``, holds more than one gain set).
    """
    found = read_gains(path)
    if controller is None:
        if len(found) != 1:
            raise ValueError(f"gains file {str(path)!r} holds gains for "
                             f"{', '.join(found)}; name the controller")
        return next(iter(found.items()))
    key = str(controller).lower().replace("-", "_")
    if key not in found:
        raise ValueError(f"gains file {str(path)!r} has no gains for {key!r}; it has "
                         f"{', '.join(found)}")
    return key, found[key]


def gains_file_metadata(path: str | Path) -> dict[str, Any]:
    """Return a gains file's metadata: its top-level keys other than ``"gains"``.

    For the shipped file (``"default"``): ``"made_by"`` (the command, the
    package version, the scores). Empty for a file that is a bare mapping of
    controllers.

    Raises
    ------
    ValueError
        A missing or unreadable file, or invalid JSON.
    """
    _, data = _load(path)
    if isinstance(data, dict) and isinstance(data.get("gains"), dict):
        return {k: v for k, v in data.items() if k != "gains"}
    return {}


def tuned_smc_ndo(gains: Gains | None = None, dt: float = 1e-4) -> SMCNDO:
    """SMC-NDO with the shipped tuned gains: the env's base controller ``"tuned_smc_ndo"``.

    Registered in the entry-point group ``ztt.controllers`` (``pyproject.toml``),
    so that ``gym.make("ztt_env:ZTTStage-v2", base_controller="tuned_smc_ndo")``
    and a hyperparameter file of the RL Zoo, whose ``env_kwargs`` hold only
    names, train over the base that ``--gains default`` gives.

    Parameters
    ----------
    gains : SMCNDOGains, optional
        Other gains (None: the shipped tuned ones, ``baselines/data/smc_ndo_tuned.json``).
    dt : float
        Sample period [s].

    Returns
    -------
    SMCNDO
    """
    if gains is None:
        gains = read_gains_file(DEFAULT_GAINS, "smc_ndo")[1]
    return SMCNDO(gains, dt)  # type: ignore[arg-type]
