"""Typed gain sets of the baselines (per-axis 3-tuples, validated at construction)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar

from ztt_env.validation import check_keys, check_per_axis

__all__ = ["Gains", "check_gain"]


def check_gain(name: str, value: Any, *, strictly_positive: bool = True) -> tuple[float, ...]:
    """Validate one gain (a float or 3 per-axis floats); return it as a 3-tuple.

    Raises
    ------
    ValueError
        If the gain is not finite, has the wrong shape, or is not positive
        (``> 0`` if ``strictly_positive``, else ``>= 0``); the message names
        the gain and its value.
    """
    return check_per_axis(f"gain {name}", value, strictly_positive=strictly_positive)


@dataclass(frozen=True)
class Gains:
    """Base class of the typed gain sets (fields are per-axis 3-tuples)."""

    #: Names of gains that must be > 0 (the others must be >= 0).
    _strict: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, check_gain(
                f.name, getattr(self, f.name), strictly_positive=f.name in self._strict))

    def to_dict(self) -> dict[str, Any]:
        """Return the gains as a JSON-serialisable dict (scalar when equal on all axes)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v[0] if v[0] == v[1] == v[2] else list(v)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Gains:
        """Build gains from a dict; unknown keys raise ``ValueError``."""
        names = {f.name for f in fields(cls)}
        check_keys(data, names, f"{cls.__name__} gain(s)")
        return cls(**data)
