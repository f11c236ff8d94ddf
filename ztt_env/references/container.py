"""The :class:`Reference` container and the names, defaults and options of the shapes."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ztt_env.validation import check_int, check_number

__all__ = ["REFERENCE_NAMES", "EVALUATION_NAMES", "DEFAULT_AMPLITUDE", "DEFAULT_DURATION",
           "SHAPE_OPTIONS", "Reference"]

#: Names accepted by :func:`make_reference`.
REFERENCE_NAMES: tuple[str, ...] = (
    "star", "logo", "spiral", "staircase", "sine", "chirp", "random",
)

#: The paper's evaluation shapes (Table 3).
EVALUATION_NAMES: tuple[str, ...] = ("star", "logo", "spiral")

#: Default per-axis amplitude (chosen, docs/model.md §4): Z 12 µm, θx 370 µrad,
#: θy 220 µrad, in SI [m, rad, rad]. Read-only.
DEFAULT_AMPLITUDE: np.ndarray = np.array([12e-6, 370e-6, 220e-6])
DEFAULT_AMPLITUDE.flags.writeable = False

#: Default duration of the path proper per shape [s] (lead-in and dwell not
#: included). ``None``: derived from the options (staircase: levels × hold,
#: sine: ``n_cycles / frequency``). For ``chirp`` it is the duration of one
#: actuator's sweep.
DEFAULT_DURATION: Mapping[str, float | None] = MappingProxyType({
    "star": 20.0, "logo": 40.0, "spiral": 30.0, "staircase": None, "sine": None,
    "chirp": 10.0, "random": 5.0,
})

_OPTIONS: dict[str, dict[str, Any]] = {
    "star": {"n_loops": 1, "ratio": 0.382, "corner": 0.1, "ramp": 0.05},
    "logo": {"lift": 0.2, "ramp": 0.3},
    "spiral": {"n_turns": 3.0, "ramp": 0.05},
    "staircase": {"step": (20e-9, 900e-9, 900e-9), "n_steps": 5, "hold": 0.5,
                  "transition": 5e-3, "settle": 0.4},
    "sine": {"frequency": 0.05, "n_cycles": 2, "ramp": 0.25},
    "chirp": {"f0": 1.0, "f1": 250.0, "actuator": None, "stroke": 1e-6, "rest": 0.5,
              "taper": 0.2},
    "random": {"kind": "sines", "n_components": 3, "min_freq": 0.05, "max_freq": 2.0,
               "spacing": "linear", "min_scale": 0.3, "ramp": 0.1},
}
#: Shape-specific options of :func:`make_reference` and their defaults (read-only).
SHAPE_OPTIONS: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {name: MappingProxyType(opts) for name, opts in _OPTIONS.items()})


#: How the per-axis vectors of the options read in messages.
_AXES_SI = "(Z [m], theta_x [rad], theta_y [rad])"


@dataclass(frozen=True, eq=False)
class Reference:
    """A sampled reference trajectory (SI units, read-only arrays).

    Parameters
    ----------
    name : str
        Shape name or, for user data, the given name / CSV file stem.
    dt : float
        Sample period [s].
    pos : numpy.ndarray
        Pose, shape (n_steps, 3), [m, rad, rad] in the order (Z, θx, θy).
    vel : numpy.ndarray
        Time derivative of ``pos``, shape (n_steps, 3), [m/s, rad/s, rad/s].
    acc : numpy.ndarray
        Time derivative of ``vel``, shape (n_steps, 3), [m/s², rad/s², rad/s²].
    metric_start : int
        First index of the metric window (after the lead-in and the dwell).
    info : dict
        JSON-serialisable record of the arguments used (``duration`` of the
        path proper [s], ``amplitude`` [SI] or None, ``lead_in``, ``dwell``,
        ``dt``, ``seed``, ``options``) and shape-specific extras.
    """

    name: str
    dt: float
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    metric_start: int
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        dt = check_number("dt", self.dt, 0.0, lo_open=True, unit="s")
        arrays = {}
        for key in ("pos", "vel", "acc"):
            arr = np.array(getattr(self, key), dtype=float)
            if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
                raise ValueError(f"{key} must have shape (n_steps, 3), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{key} has non-finite values")
            arr.flags.writeable = False
            arrays[key] = arr
        if not arrays["pos"].shape == arrays["vel"].shape == arrays["acc"].shape:
            raise ValueError("pos, vel and acc must have the same shape, got "
                             f"{arrays['pos'].shape}, {arrays['vel'].shape}, "
                             f"{arrays['acc'].shape}")
        n = arrays["pos"].shape[0]
        metric_start = check_int("metric_start", self.metric_start, 0, n - 1)
        for key, arr in arrays.items():
            object.__setattr__(self, key, arr)
        object.__setattr__(self, "metric_start", metric_start)
        object.__setattr__(self, "dt", dt)

    @property
    def n_steps(self) -> int:
        """Number of samples."""
        return int(self.pos.shape[0])

    @property
    def t(self) -> np.ndarray:
        """Sample times [s], shape (n_steps,), starting at 0."""
        return np.arange(self.n_steps) * self.dt

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]: ``(n_steps - 1) * dt``.

        Equals lead-in + dwell + the duration of the path proper.
        """
        return (self.n_steps - 1) * self.dt

    def __repr__(self) -> str:
        return (f"Reference(name={self.name!r}, dt={self.dt!r}, n_steps={self.n_steps}, "
                f"duration={self.duration:.4g} s, metric_start={self.metric_start})")



def _jsonable(obj: Any) -> Any:
    """Convert numpy scalars / arrays (nested in dicts, lists, tuples) to plain Python."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
