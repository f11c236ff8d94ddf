"""The calibrated evaluation references and hysteresis test (docs/model.md §4, calibration v2).

The paper gives no durations for its star, logo and spiral references, the
spiral's amplitudes only (through its SMC-NDO errors as a percentage of the
motion), and no frequency for its hysteresis sine. ``ztt calibrate`` fits
what the paper leaves free to Table 3's *PID* row and the PID hysteresis
row, and writes a versioned JSON file:

- spiral: amplitudes fixed as the paper implies; the duration is fitted;
- star, logo: duration and per-axis amplitudes fitted, with the in-plane
  amplitude ratio θx:θy within a factor of 3 of the shape's own proportion;
- the hysteresis sine: one frequency for the three axes.

Every PID cell is recorded with its residual (sim / paper). The fit runs on
the noise seeds :data:`CALIBRATION_NOISE_SEEDS`, which the benchmark does not
use. The copy shipped in the package, ``ztt_env/data/calibration.json``, is
what ``ztt bench`` and :func:`calibrated_reference` use by default. No plant
or controller parameter is part of the calibration.

File format (``format_version`` 2)::

    {"format_version": 2, "calibration_id": "cal2-...", "created": "ISO date",
     "fitted_to": "...", "method": "...", "noise_seeds": [...],
     "plant_sha256": "...",
     "references": {"star": {"duration_s": 61.2,
                             "amplitude": {"Z_um": 3.1, "theta_x_urad": 370.0,
                                           "theta_y_urad": 80.4},
                             "fitted": ["duration", ...], "proportion": {...},
                             "pid_rmse_sim": {...}, "pid_rmse_paper": {...},
                             "ratio": {...}},
                    ...},
     "hysteresis": {"frequency_hz": 0.008, "n_cycles": 2, "pid_pct_sim": {...},
                    "pid_pct_paper": {...}, "ratio": {...}}}
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ztt_env.params import DEFAULT_DT, StageParams
from ztt_env.protocol import CALIBRATION_NOISE_SEEDS
from ztt_env.references import EVALUATION_NAMES, Reference, make_reference

__all__ = [
    "CALIBRATION_FORMAT_VERSION",
    "CALIBRATION_NOISE_SEEDS",
    "AMPLITUDE_KEYS",
    "load_calibration",
    "default_calibration",
    "calibrated_reference",
    "calibration_path",
    "plant_sha256",
    "hysteresis_frequency",
    "SPEED_RANGE",
    "check_speed",
]

#: Version of the calibration file layout this code reads and writes.
CALIBRATION_FORMAT_VERSION = 2
#: The speed variants ×k of a calibrated reference (its duration divided by k), lowest
#: and highest.
SPEED_RANGE: tuple[float, float] = (1.0, 100.0)
#: Amplitude keys of a calibration entry, in axis order, with their SI factor.
AMPLITUDE_KEYS: tuple[tuple[str, float], ...] = (
    ("Z_um", 1e-6), ("theta_x_urad", 1e-6), ("theta_y_urad", 1e-6),
)


def calibration_path() -> Path:
    """Return the path of the calibration file shipped with the package."""
    return Path(str(resources.files("ztt_env") / "data" / "calibration.json"))


def plant_sha256(params: StageParams) -> str:
    """Return the hash a calibration records of the plant it was fitted on.

    SHA-256 of :meth:`StageParams.to_dict` as sorted-key JSON: any parameter
    (including ``dt``) that differs gives another hash.
    """
    return hashlib.sha256(json.dumps(params.to_dict(), sort_keys=True).encode()).hexdigest()


def _check_entry(name: str, entry: Any, source: str) -> None:
    if not isinstance(entry, dict):
        raise ValueError(f"{source}: references[{name!r}] must be an object, got {entry!r}")
    d = entry.get("duration_s")
    if isinstance(d, bool) or not isinstance(d, (int, float)) or not np.isfinite(d) or d <= 0:
        raise ValueError(f"{source}: references[{name!r}].duration_s={d!r} must be a "
                         "finite number > 0 [s]")
    amp = entry.get("amplitude")
    if not isinstance(amp, dict):
        raise ValueError(f"{source}: references[{name!r}].amplitude must be an object with "
                         f"keys {[k for k, _ in AMPLITUDE_KEYS]}")
    for key, _ in AMPLITUDE_KEYS:
        a = amp.get(key)
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not np.isfinite(a) or a <= 0:
            raise ValueError(f"{source}: references[{name!r}].amplitude.{key}={a!r} must "
                             "be a finite number > 0")


def load_calibration(path: str | Path | None = None) -> dict[str, Any]:
    """Read and validate a calibration file.

    Parameters
    ----------
    path : str or Path, optional
        A file written by ``ztt calibrate``; default the packaged one.

    Returns
    -------
    dict
        The parsed file (see the module docstring for its layout).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        If the file is not valid JSON, has another ``format_version``, or an
        entry has a missing or non-positive duration or amplitude, or the
        hysteresis frequency is missing or non-positive.
    """
    p = calibration_path() if path is None else Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"calibration file {str(p)!r} does not exist")
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"calibration file {str(p)!r} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format_version") != CALIBRATION_FORMAT_VERSION:
        got = data.get("format_version") if isinstance(data, dict) else None
        raise ValueError(f"calibration file {str(p)!r} has format_version={got!r}; this "
                         f"version of ztt reads {CALIBRATION_FORMAT_VERSION} "
                         "(rerun `ztt calibrate`)")
    refs = data.get("references")
    if not isinstance(refs, dict) or not refs:
        raise ValueError(f"calibration file {str(p)!r} has no 'references' object")
    for name, entry in refs.items():
        _check_entry(name, entry, str(p))
    hy = data.get("hysteresis")
    f = hy.get("frequency_hz") if isinstance(hy, dict) else None
    if not isinstance(f, (int, float)) or not np.isfinite(f) or f <= 0:
        raise ValueError(f"calibration file {str(p)!r}: hysteresis.frequency_hz={f!r} must be "
                         "a finite number > 0 [Hz]")
    return data


@lru_cache(maxsize=1)
def _packaged() -> dict[str, Any]:
    return load_calibration(None)


def default_calibration() -> dict[str, Any]:
    """Return the packaged calibration (read once; do not mutate it)."""
    return _packaged()


def hysteresis_frequency(calibration: dict[str, Any] | str | Path | None = None) -> float:
    """Return the calibrated frequency of the hysteresis sine [Hz].

    Parameters
    ----------
    calibration : dict or path, optional
        A calibration or its file; default the packaged one.
    """
    cal = (default_calibration() if calibration is None
           else calibration if isinstance(calibration, dict) else load_calibration(calibration))
    return float(cal["hysteresis"]["frequency_hz"])


def check_speed(speed: float) -> float:
    """Check a speed variant ×k of a calibrated reference; return it as a float.

    Parameters
    ----------
    speed : float
        The factor k the duration is divided by, in :data:`SPEED_RANGE`.

    Raises
    ------
    ValueError
        ``"speed=<value> must be in [1, 100] ..."`` outside that range.
    """
    lo, hi = SPEED_RANGE
    if not (lo <= float(speed) <= hi):
        raise ValueError(f"speed={speed!r} must be in [{lo:g}, {hi:g}] (×k divides the "
                         "duration by k)")
    return float(speed)


def calibrated_reference(name: str, calibration: dict[str, Any] | str | Path | None = None,
                         *, time_scale: float = 1.0, speed: float = 1.0,
                         dt: float = DEFAULT_DT) -> Reference:
    """Build an evaluation reference with its calibrated duration and amplitudes.

    Parameters
    ----------
    name : str
        One of :data:`~ztt_env.references.EVALUATION_NAMES` present in the
        calibration.
    calibration : dict or path, optional
        A calibration (as :func:`load_calibration` returns) or its file;
        default the packaged one.
    time_scale : float, optional
        Multiplies the duration *and* the amplitudes, in (0, 1]: a shorter
        trace at the same speed (used by ``ztt bench --quick``). Default 1.
    speed : float, optional
        Speed variant ×k (docs/model.md §4): the same shape and amplitudes
        with the duration divided by ``speed``, in :data:`SPEED_RANGE`. Default 1.
    dt : float, optional
        Sample period [s].

    Returns
    -------
    Reference
        ``info["calibration_id"]`` names the calibration used.

    Raises
    ------
    ValueError
        On a name the calibration lacks, a ``time_scale`` outside (0, 1] or a
        ``speed`` outside :data:`SPEED_RANGE`.
    """
    cal = (default_calibration() if calibration is None
           else calibration if isinstance(calibration, dict) else load_calibration(calibration))
    refs = cal["references"]
    if name not in refs:
        raise ValueError(f"reference {name!r} is not in the calibration; it has "
                         f"{sorted(refs)} (evaluation shapes: {list(EVALUATION_NAMES)})")
    if not (0.0 < float(time_scale) <= 1.0):
        raise ValueError(f"time_scale={time_scale!r} must be in (0, 1]")
    check_speed(speed)
    entry = refs[name]
    amp = np.array([entry["amplitude"][k] * f for k, f in AMPLITUDE_KEYS]) * time_scale
    ref = make_reference(name, dt=dt,
                         duration=float(entry["duration_s"]) * time_scale / float(speed),
                         amplitude=amp)
    ref.info["calibration_id"] = cal.get("calibration_id")
    ref.info["speed"] = float(speed)
    return ref
