"""Typed search spaces of the baselines' gains (per axis by default, or one shared set).

Each gain of a law gets a range; gains that span decades are searched
log-uniformly. The paper's Table 2 gains must lie inside every range: they
are enqueued as trial 0, so a study's curve starts at the paper. A
registered controller of your own (:mod:`ztt_env.loop.registry`) is tuned
too if its gain class declares ``ranges`` (``{gain: (low, high)}``, searched
log-uniformly when ``high / low >= 100``); its default gains are trial 0.

Parameter names are ``<gain>_<axis>`` (``l_theta_y``) per axis, or the bare
gain name with ``shared=True``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from baselines import CONTROLLERS, gains_type
from baselines.base import Gains
from ztt_env.loop.registry import controller_names, normalise_name
from ztt_env.paper import AXES

__all__ = ["GainRange", "SearchSpace", "DEFAULT_RANGES", "default_space", "parse_bounds",
           "CONTROLLER_NAMES", "tunable_names"]

#: Controllers the tuner knows (the keys of :data:`baselines.GAINS`).
CONTROLLER_NAMES: tuple[str, ...] = ("pid", "smc", "smc_ndo")


@dataclass(frozen=True)
class GainRange:
    """Search range of one gain.

    Parameters
    ----------
    name : str
        Gain field name (e.g. ``"l"``).
    low, high : float
        Bounds in the gain's unit (see the gain class), ``low < high``; both
        > 0 when ``log``.
    log : bool
        Search log-uniformly (the gain spans decades).
    """

    name: str
    low: float
    high: float
    log: bool = True

    def __post_init__(self) -> None:
        lo, hi = float(self.low), float(self.high)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"bounds of {self.name}: [{self.low!r}, {self.high!r}] must be "
                             "finite")
        if not lo < hi:
            raise ValueError(f"bounds of {self.name}: [{self.low!r}, {self.high!r}] is empty; "
                             "need low < high")
        if self.log and lo <= 0.0:
            raise ValueError(f"bounds of {self.name}: [{self.low!r}, {self.high!r}] must be "
                             "> 0 for a log-uniform gain")
        if not self.log and lo < 0.0:
            raise ValueError(f"bounds of {self.name}: [{self.low!r}, {self.high!r}] must be "
                             ">= 0 (gains are non-negative)")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    def contains(self, value: float) -> bool:
        """Whether ``value`` lies in ``[low, high]``."""
        return self.low <= float(value) <= self.high


#: Default ranges per controller. SMC/SMC-NDO: every gain log-uniform over
#: 1/30 .. 30 times the paper's (a decade and a half either way); the NDO gain
#: ``l`` from 10 to 2e4 effort s/m (observer rates l/m from 4 to about 29 000
#: 1/s; forward Euler at 10 kHz is unstable past l/m = 2/dt, i.e. l ≈ 1.4e4 on
#: θy and 5.3e4 on Z, so the top of the range reaches the divergent region,
#: which the constraints reject). PID: ``kp`` and ``ki`` log-uniform around
#: the paper's, ``kd`` uniform from 0 (the paper's) to 300 effort s/m (about
#: twice the nominal damping ``c`` of the Z axis).
DEFAULT_RANGES: Mapping[str, tuple[GainRange, ...]] = {
    "pid": (GainRange("kp", 1.0, 1e6), GainRange("ki", 1e5, 1e9),
            GainRange("kd", 0.0, 300.0, log=False)),
    "smc": (GainRange("lambda_p", 50.0 / 30, 50.0 * 30),
            GainRange("lambda_i", 13e6 / 30, 13e6 * 30),
            GainRange("lambda_d", 100.0 / 30, 100.0 * 30),
            GainRange("a1", 2.5 / 30, 2.5 * 30), GainRange("a2", 0.6 / 30, 0.6 * 30)),
}
DEFAULT_RANGES = {**DEFAULT_RANGES, "smc_ndo": DEFAULT_RANGES["smc"] + (
    GainRange("l", 10.0, 2e4),)}


def tunable_names() -> tuple[str, ...]:
    """Return the controllers the tuner knows: the paper's, then registered ones with ranges.

    A registered controller of your own is tunable if its gain class declares
    ``ranges``; one that cannot be loaded (a broken entry point) is left out here, so
    that it fails only when it is asked for.
    """
    own = []
    for name in controller_names():
        if name in CONTROLLERS or name in CONTROLLER_NAMES:
            continue
        try:
            ranges = getattr(gains_type(name), "ranges", None)
        except Exception:  # noqa: BLE001 - no gain class, or a package that fails to import
            continue
        if isinstance(ranges, Mapping):
            own.append(name)
    return CONTROLLER_NAMES + tuple(own)


def _check_controller(controller: str) -> str:
    key = normalise_name(controller)
    if key not in CONTROLLER_NAMES and key not in tunable_names():
        raise ValueError(f"unknown controller {controller!r}; allowed: "
                         f"{', '.join(tunable_names())}")
    return key


def _declared_ranges(key: str) -> tuple[GainRange, ...]:
    """Return the search ranges a registered controller's gain class declares (``ranges``)."""
    return tuple(GainRange(n, float(lo), float(hi), log=lo > 0 and hi / lo >= 100.0)
                 for n, (lo, hi) in gains_type(key).ranges.items())  # type: ignore[attr-defined]


@dataclass(frozen=True)
class SearchSpace:
    """The gains one study searches.

    Parameters
    ----------
    controller : {"pid", "smc", "smc_ndo"}
    ranges : tuple of GainRange
        One per gain of the law (all of them).
    shared : bool
        One value per gain for the three axes instead of one per axis.
    """

    controller: str
    ranges: tuple[GainRange, ...]
    shared: bool = False

    def __post_init__(self) -> None:
        key = _check_controller(self.controller)
        object.__setattr__(self, "controller", key)
        names = [f.name for f in fields(gains_type(key))]
        got = [r.name for r in self.ranges]
        if sorted(got) != sorted(names):
            raise ValueError(f"{key} search space must have one range per gain {names}; "
                             f"got {got}")
        paper = self.paper_gains()
        for r in self.ranges:
            for ax, v in enumerate(getattr(paper, r.name)):
                if not r.contains(v):
                    raise ValueError(f"bounds of {r.name}: [{r.low!r}, {r.high!r}] exclude the "
                                     f"paper's {r.name}={v!r} on {AXES[ax]} (it is trial 0)")

    @property
    def gains_type(self) -> type[Gains]:
        """The gain class of the controller."""
        return gains_type(self.controller)

    def paper_gains(self) -> Gains:
        """Return the paper's Table 2 gains of the controller (one of your own: its defaults)."""
        paper = getattr(self.gains_type, "paper", None)
        return paper() if paper is not None else self.gains_type()

    def param_names(self) -> list[str]:
        """Optuna parameter names, in a fixed order."""
        if self.shared:
            return [r.name for r in self.ranges]
        return [f"{r.name}_{ax}" for r in self.ranges for ax in AXES]

    def distributions(self) -> dict[str, Any]:
        """Optuna distributions by parameter name."""
        from optuna.distributions import FloatDistribution  # the tune extra: only here

        out = {}
        for r in self.ranges:
            for p in ([r.name] if self.shared else [f"{r.name}_{ax}" for ax in AXES]):
                out[p] = FloatDistribution(r.low, r.high, log=r.log)
        return out

    def suggest(self, trial: Any) -> dict[str, float]:
        """Draw every parameter from an Optuna trial; return the parameters by name."""
        return {p: trial.suggest_float(p, d.low, d.high, log=d.log)
                for p, d in self.distributions().items()}

    def gains_from_params(self, params: Mapping[str, float]) -> dict[str, Any]:
        """Turn Optuna parameters into a gain dict for :func:`baselines.make_controller`.

        Shared gains are scalars; per-axis gains are lists of 3 floats (the
        ``gains.json`` format).
        """
        out: dict[str, Any] = {}
        for r in self.ranges:
            if self.shared:
                out[r.name] = float(params[r.name])
            else:
                out[r.name] = [float(params[f"{r.name}_{ax}"]) for ax in AXES]
        return out

    def params_from_gains(self, gains: Gains) -> dict[str, float]:
        """Turn a gain object into Optuna parameters (shared: its first axis must equal all)."""
        out = {}
        for r in self.ranges:
            v = getattr(gains, r.name)
            if self.shared:
                if not v[0] == v[1] == v[2]:
                    raise ValueError(f"gain {r.name}={v!r} differs per axis; a shared space "
                                     "holds one value")
                out[r.name] = float(v[0])
            else:
                out.update({f"{r.name}_{ax}": float(v[i]) for i, ax in enumerate(AXES)})
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description (for the study metadata)."""
        return {"controller": self.controller, "shared": self.shared,
                "ranges": {r.name: {"low": r.low, "high": r.high, "log": r.log}
                           for r in self.ranges}}


def parse_bounds(spec: str | None) -> dict[str, tuple[float, float]]:
    """Parse ``"l=10:1e4,a1=0.1:10"`` into ``{"l": (10.0, 1e4), "a1": (0.1, 10.0)}``.

    Raises
    ------
    ValueError
        On an entry that is not ``NAME=LOW:HIGH`` with two numbers.
    """
    out: dict[str, tuple[float, float]] = {}
    if not spec:
        return out
    for item in spec.split(","):
        item = item.strip()
        if not item:
            continue
        name, eq, rng = item.partition("=")
        lo, colon, hi = rng.partition(":")
        try:
            if not (eq and colon and name.strip()):
                raise ValueError
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"bounds entry {item!r} must be NAME=LOW:HIGH with two numbers "
                             "(e.g. l=10:1e4)") from None
    return out


def default_space(controller: str, shared: bool = False,
                  bounds: Mapping[str, tuple[float, float]] | None = None) -> SearchSpace:
    """Return the default search space of ``controller``, with optional bound overrides.

    Parameters
    ----------
    controller : {"pid", "smc", "smc_ndo"}
    shared : bool
        One gain set for all axes.
    bounds : mapping of str to (low, high), optional
        Replace the default range of the named gains (same log/linear kind).

    Raises
    ------
    ValueError
        On an unknown controller or gain name, or an empty, non-finite or
        non-positive (log) range, or a range that excludes the paper's gain.
    """
    key = _check_controller(controller)
    ranges = {r.name: r for r in (DEFAULT_RANGES[key] if key in DEFAULT_RANGES
                                  else _declared_ranges(key))}
    for name, (lo, hi) in (bounds or {}).items():
        if name not in ranges:
            raise ValueError(f"unknown {key} gain {name!r}; allowed: "
                             f"{', '.join(sorted(ranges))}")
        ranges[name] = replace(ranges[name], low=lo, high=hi)
    return SearchSpace(key, tuple(ranges.values()), bool(shared))
