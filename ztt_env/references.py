"""Reference trajectories of the ZΘxΘy stage (MODEL.md §4).

Every reference is a smooth, time-parameterised pose ``(p, ṗ, p̈)`` sampled at
``dt`` (default 10 kHz), in SI units and in the axis order ``(Z, theta_x,
theta_y)``: ``pos`` is ``(n_steps, 3)`` in [m, rad, rad], ``vel`` in [m/s,
rad/s] and ``acc`` in [m/s², rad/s²]. Each reference is laid out as

1. a minimum-jerk (quintic) **lead-in** from the origin at rest to the first
   point of the path (``lead_in`` s),
2. a **dwell** at rest on that point (``dwell`` s),
3. the **path proper**, from index :attr:`Reference.metric_start` to the end;
   it is traced with a time scaling that starts and stops at zero speed, so
   the last sample is at rest. Metrics use this window only.

Velocities and accelerations are analytic: a path ``p(s)`` that is C2 in its
parameter ``s`` is composed with a time scaling ``s(t)`` by the chain rule
``ṗ = p_s ṡ`` and ``p̈ = p_ss ṡ² + p_s s̈``; corners are either rounded or
traced at rest, so the acceleration stays bounded and continuous.

Shapes (:data:`REFERENCE_NAMES`):

``star``
    Five-pointed star in the (θx, θy) plane (outer/inner radius ratio 0.382,
    Gaussian-rounded corners), Z at ``+amp_Z`` on the outer points and
    ``-amp_Z`` on the inner ones. Default 20 s.
``logo``
    The letters R M R L written as pen strokes in the (θx, θy) plane
    (θy along the writing direction, letter height along θx), every line or
    arc traced rest to rest, with a small Z lift on the pen-up moves.
    Default 40 s.
``spiral``
    3D Archimedean spiral: radius linear in angle in (θx, θy), Z rising
    linearly from ``-amp_Z`` to ``+amp_Z``. Default 30 s, 3 turns.
``staircase``
    Steps of 20 nm (Z) and 900 nrad (θx, θy) at once, up then down, for the
    resolution test. Duration derived from the options.
``sine``
    In-phase sinusoids on the three axes for the hysteresis test (0.05 Hz,
    2 cycles, 0.8 × :data:`DEFAULT_AMPLITUDE`).
``chirp``
    Linear 1 → 250 Hz sweep of one actuator at a time (system
    identification), mapped to the pose by the nominal kinematics.
``random``
    Seeded sums of random sinusoids for training; never an evaluation shape.

User trajectories enter through :func:`from_array` and :func:`from_csv`;
:func:`load_reference` accepts either a name or a CSV path.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from ztt_env.paper import AXES
from ztt_env.params import StageParams

__all__ = [
    "REFERENCE_NAMES",
    "EVALUATION_NAMES",
    "DEFAULT_AMPLITUDE",
    "DEFAULT_DURATION",
    "SHAPE_OPTIONS",
    "Reference",
    "make_reference",
    "from_array",
    "from_csv",
    "load_reference",
    "chirp_signal",
    "probe_margin",
    "check_in_range",
]

#: Names accepted by :func:`make_reference`.
REFERENCE_NAMES: tuple[str, ...] = (
    "star", "logo", "spiral", "staircase", "sine", "chirp", "random",
)

#: The paper's evaluation shapes (Table 3).
EVALUATION_NAMES: tuple[str, ...] = ("star", "logo", "spiral")

#: Default per-axis amplitude (chosen, MODEL.md §4): Z 12 µm, θx 370 µrad,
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
    "random": {"n_components": 3, "min_freq": 0.05, "max_freq": 2.0, "min_scale": 0.3,
               "ramp": 0.1},
}
#: Shape-specific options of :func:`make_reference` and their defaults (read-only).
SHAPE_OPTIONS: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {name: MappingProxyType(opts) for name, opts in _OPTIONS.items()})

_SINE_AMPLITUDE_FACTOR = 0.8
_LETTER_WIDTH = 0.6  # logo letters: width and gap in units of the letter height
_LETTER_GAP = 0.3
_CSV_COLUMNS = ("t", "Z_um", "theta_x_urad", "theta_y_urad")


# ============================================================== the container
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
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt={self.dt!r} must be a finite number > 0 [s]")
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
        if not (isinstance(self.metric_start, (int, np.integer)) and 0 <= self.metric_start < n):
            raise ValueError(f"metric_start={self.metric_start!r} must be an integer in "
                             f"[0, {n - 1}]")
        for key, arr in arrays.items():
            object.__setattr__(self, key, arr)
        object.__setattr__(self, "metric_start", int(self.metric_start))
        object.__setattr__(self, "dt", float(self.dt))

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


# ====================================================== time scalings, pieces
def _smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smoothstep ``10x³ − 15x⁴ + 6x⁵`` on [0, 1] and its two derivatives."""
    x = np.clip(x, 0.0, 1.0)
    s = x**3 * (10.0 - 15.0 * x + 6.0 * x**2)
    ds = 30.0 * x**2 * (1.0 - x) ** 2
    dds = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return s, ds, dds


def _smooth_trapezoid(tau: np.ndarray, ramp: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest time scaling on τ ∈ [0, 1] with a smoothstep-shaped speed profile.

    The speed rises from 0 to a plateau over the fraction ``ramp`` of the
    time, stays constant, and falls back to 0 symmetrically; acceleration is
    zero at both ends (C2, jerk continuous). ``ramp = 0.5`` has no plateau.

    Returns
    -------
    s, ds, dds : numpy.ndarray
        ``s(τ)`` from 0 to 1, ``ds/dτ`` and ``d²s/dτ²``, each the shape of ``tau``.
    """
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    r = float(ramp)
    v = 1.0 / (1.0 - r)  # plateau speed so that s(1) = 1

    def integral(x: np.ndarray) -> np.ndarray:  # ∫0^x smoothstep, = 1/2 at x = 1
        return x**4 * (2.5 - 3.0 * x + x**2)

    s = v * (tau - 0.5 * r)
    ds = np.full_like(tau, v)
    dds = np.zeros_like(tau)
    head = tau < r
    x = tau[head] / r
    sm, dsm, _ = _smoothstep(x)
    s[head] = v * r * integral(x)
    ds[head] = v * sm
    dds[head] = v * dsm / r
    tail = tau > 1.0 - r
    x = (1.0 - tau[tail]) / r
    sm, dsm, _ = _smoothstep(x)
    s[tail] = 1.0 - v * r * integral(x)
    ds[tail] = v * sm
    dds[tail] = -v * dsm / r
    return s, ds, dds


Triple = tuple[np.ndarray, np.ndarray, np.ndarray]
PathFn = Callable[[np.ndarray], Triple]  # s (m,) -> p, p_s, p_ss, each (m, 3)
PieceFn = Callable[[np.ndarray, float], Triple]  # (t_local (m,), T) -> p, v, a


@dataclass(frozen=True)
class _Piece:
    """A time interval of a trajectory: ``fn(t_local, T) -> (p, v, a)`` on [0, T]."""

    duration: float
    fn: PieceFn
    tag: tuple = ()


def _hold_piece(point: np.ndarray, duration: float, tag: tuple = ()) -> _Piece:
    point = np.asarray(point, dtype=float)

    def fn(tl: np.ndarray, _T: float) -> Triple:
        p = np.broadcast_to(point, (tl.size, 3)).copy()
        return p, np.zeros_like(p), np.zeros_like(p)

    return _Piece(duration, fn, tag)


def _path_piece(path: PathFn, duration: float, ramp: float | None, tag: tuple = ()) -> _Piece:
    """Trace ``path(s)``, s ∈ [0, 1], rest to rest in ``duration`` s.

    ``ramp=None`` uses the minimum-jerk (quintic) scaling, otherwise the smooth
    trapezoid with that ramp fraction.
    """

    def fn(tl: np.ndarray, T: float) -> Triple:
        tau = tl / T
        if ramp is None:
            s, ds, dds = _smoothstep(tau)
        else:
            s, ds, dds = _smooth_trapezoid(tau, ramp)
        ds = (ds / T)[:, None]
        dds = (dds / T**2)[:, None]
        p, ps, pss = path(s)
        return p, ps * ds, pss * ds**2 + ps * dds

    return _Piece(duration, fn, tag)


def _line(p0: np.ndarray, p1: np.ndarray) -> PathFn:
    p0 = np.asarray(p0, dtype=float)
    d = np.asarray(p1, dtype=float) - p0

    def path(s: np.ndarray) -> Triple:
        ones = np.ones((s.size, 1))
        return p0 + s[:, None] * d, ones * d, np.zeros((s.size, 3))

    return path


def _min_jerk_piece(p0: np.ndarray, p1: np.ndarray, duration: float, tag: tuple = ()) -> _Piece:
    return _path_piece(_line(p0, p1), duration, None, tag)


def _render(pieces: list[_Piece], dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                        np.ndarray]:
    """Sample a sequence of pieces at ``dt``; the last sample is the end of the last piece.

    Piece boundaries are snapped to the sample grid (cumulative rounding, so
    the total duration is kept to within half a sample).

    Returns
    -------
    pos, vel, acc : numpy.ndarray
        Shape (n, 3) each, ``n = bounds[-1] + 1``.
    bounds : numpy.ndarray
        Shape (len(pieces) + 1,), the sample index where each piece starts,
        then the index of the final sample.
    """
    ends = np.rint(np.cumsum([pc.duration for pc in pieces]) / dt).astype(np.int64)
    bounds = np.concatenate([[0], ends])
    counts = np.diff(bounds)
    if np.any(counts < 2):
        bad = int(np.argmin(counts))
        raise ValueError(f"a segment of {pieces[bad].duration!r} s is too short for "
                         f"dt={dt!r} s (needs at least 2 samples)")
    n = int(bounds[-1]) + 1
    pos, vel, acc = (np.empty((n, 3)) for _ in range(3))
    for i, pc in enumerate(pieces):
        k0, k1 = int(bounds[i]), int(bounds[i + 1])
        if i == len(pieces) - 1:
            k1 += 1  # the final sample: the end of the last piece
        tl = np.arange(k1 - k0) * dt
        p, v, a = pc.fn(tl, counts[i] * dt)
        pos[k0:k1], vel[k0:k1], acc[k0:k1] = p, v, a
    return pos, vel, acc, bounds


@dataclass
class _Build:
    """What a shape builder returns: pieces of the path proper and how to scale them.

    The pieces are in "unit" coordinates; the rendered path is multiplied per
    axis by ``gain``, after division by its sampled max |value| on the axes
    where ``normalise`` is True (so that the sampled peak equals ``gain``).
    ``indexed(bounds)`` adds info that needs absolute sample indices.
    """

    pieces: list[_Piece]
    gain: np.ndarray
    normalise: tuple[bool, bool, bool] = (False, False, False)
    info: dict = field(default_factory=dict)
    indexed: Callable[[np.ndarray, list[_Piece]], dict] | None = None


# =================================================================== shapes
def _star(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Five-pointed star, Gaussian-rounded corners, Z +1 at outer and −1 at inner points."""
    n_loops = _int_option("n_loops", opt["n_loops"], 1)
    ratio = _float_option("ratio", opt["ratio"], 0.0, 1.0, lo_open=True, hi_open=True)
    corner = _float_option("corner", opt["corner"], 0.0, 0.5, lo_open=True)
    ramp = _float_option("ramp", opt["ramp"], 0.0, 0.5, lo_open=True)
    k = np.arange(10)
    radius = np.where(k % 2 == 0, 1.0, ratio)
    phi = 0.5 * np.pi + k * np.pi / 5.0  # first vertex: the outer point at +θx
    verts = np.column_stack([radius * np.sin(phi), radius * np.cos(phi)])  # (θx, θy)
    closed = np.vstack([verts, verts[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()  # arc-length fraction
    n_dense = 4000
    u = np.arange(n_dense) / n_dense
    pts = np.column_stack([np.interp(u, cum, closed[:, j]) for j in range(2)])
    # Circular convolution with a Gaussian (σ = corner × edge length): edges stay
    # straight, corners become C∞ arcs.
    sigma = corner * seg[0] / seg.sum()
    lag = np.minimum(u, 1.0 - u)
    kernel = np.exp(-0.5 * (lag / sigma) ** 2)
    kernel /= kernel.sum()
    smooth = np.real(np.fft.ifft(np.fft.fft(pts, axis=0) * np.fft.fft(kernel)[:, None], axis=0))
    spline = CubicSpline(np.append(u, 1.0), np.vstack([smooth, smooth[:1]]),
                         bc_type="periodic", extrapolate="periodic")
    w = 10.0 * np.pi  # Z = cos(w u): +1 at u = k/5 (outer), -1 at u = k/5 + 1/10 (inner)

    def path(s: np.ndarray) -> Triple:
        uu = n_loops * s
        p = np.column_stack([np.cos(w * uu), spline(uu)])
        ps = n_loops * np.column_stack([-w * np.sin(w * uu), spline(uu, 1)])
        pss = n_loops**2 * np.column_stack([-w**2 * np.cos(w * uu), spline(uu, 2)])
        return p, ps, pss

    return _Build([_path_piece(path, duration, ramp)], amp, (True, True, True))


def _letters() -> list[list[tuple[str, Any]]]:
    """Pen strokes of "RMRL" in letter coordinates (u along writing, v up, height 1).

    Each stroke is a list of primitives ``("line", p0, p1)`` or
    ``("arc", centre, (ru, rv), a0, a1)`` (angles in rad, measured from +u).
    """
    width, gap = _LETTER_WIDTH, _LETTER_GAP

    def r_letter(u0: float) -> list[list[tuple[str, Any]]]:
        return [[("line", (u0, 0.0), (u0, 1.0)),                         # stem up
                 ("arc", (u0, 0.75), (width * 0.85, 0.25), 0.5 * np.pi, -0.5 * np.pi),  # bowl
                 ("line", (u0, 0.5), (u0 + width, 0.0))]]                 # leg

    def m_letter(u0: float) -> list[list[tuple[str, Any]]]:
        pts = [(u0, 0.0), (u0, 1.0), (u0 + 0.5 * width, 0.4), (u0 + width, 1.0),
               (u0 + width, 0.0)]
        return [[("line", a, b) for a, b in zip(pts[:-1], pts[1:], strict=True)]]

    def l_letter(u0: float) -> list[list[tuple[str, Any]]]:
        return [[("line", (u0, 1.0), (u0, 0.0)), ("line", (u0, 0.0), (u0 + width, 0.0))]]

    pitch = width + gap
    return [*r_letter(0.0), *m_letter(pitch), *r_letter(2 * pitch), *l_letter(3 * pitch)]


def _logo(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Write RMRL as pen strokes, each line/arc traced rest to rest, Z lift on pen-up."""
    lift = _float_option("lift", opt["lift"], 0.0, 1.0)
    ramp = _float_option("ramp", opt["ramp"], 0.0, 0.5, lo_open=True)
    strokes = _letters()
    word_width = 4 * _LETTER_WIDTH + 3 * _LETTER_GAP

    def to_unit(uv: Any) -> np.ndarray:  # letter (u, v) -> unit (Z, θx, θy) in [-1, 1]
        return np.array([0.0, 2.0 * uv[1] - 1.0, 2.0 * uv[0] / word_width - 1.0])

    def arc(centre: Any, radii: Any, a0: float, a1: float) -> tuple[PathFn, float]:
        c = to_unit(centre)
        ry, rx = 2.0 * radii[0] / word_width, 2.0 * radii[1]  # θy and θx semi-axes
        da = a1 - a0

        def path(s: np.ndarray) -> Triple:
            a = a0 + da * s
            zeros = np.zeros_like(a)
            p = c + np.column_stack([zeros, rx * np.sin(a), ry * np.cos(a)])
            ps = da * np.column_stack([zeros, rx * np.cos(a), -ry * np.sin(a)])
            pss = -da**2 * np.column_stack([zeros, rx * np.sin(a), ry * np.cos(a)])
            return p, ps, pss

        a = np.linspace(a0, a1, 401)
        length = float(np.sum(np.hypot(np.diff(rx * np.sin(a)), np.diff(ry * np.cos(a)))))
        return path, length

    def pen_up(p0: np.ndarray, p1: np.ndarray) -> PathFn:
        line = _line(p0, p1)

        def path(s: np.ndarray) -> Triple:  # Z bump 64 s³(1−s)³: peak `lift`, C2 at the ends
            p, ps, pss = line(s)
            c = 64.0 * lift
            p[:, 0] += c * s**3 * (1.0 - s) ** 3
            ps[:, 0] += c * 3.0 * s**2 * (1.0 - s) ** 2 * (1.0 - 2.0 * s)
            pss[:, 0] += c * 6.0 * s * (1.0 - s) * (1.0 - 5.0 * s + 5.0 * s**2)
            return p, ps, pss

        return path

    # (path, length, pen_down) for every primitive, in writing order.
    prims: list[tuple[PathFn, float, bool]] = []
    last: np.ndarray | None = None
    for stroke in strokes:
        for prim in stroke:
            if prim[0] == "line":
                p0, p1 = to_unit(prim[1]), to_unit(prim[2])
                path, length = _line(p0, p1), float(np.linalg.norm(p1 - p0))
                start = p0
            else:
                path, length = arc(*prim[1:])
                start = path(np.zeros(1))[0][0]
            if last is not None and prim is stroke[0]:
                prims.append((pen_up(last, start), float(np.linalg.norm(start - last)), False))
            prims.append((path, length, True))
            last = path(np.ones(1))[0][0]
    # Time in proportion to length, plus a fixed share so short moves are not abrupt.
    weights = np.array([length + 0.1 for _, length, _ in prims])
    times = duration * weights / weights.sum()
    pieces = [_path_piece(path, T, ramp, ("pen_down" if down else "pen_up",))
              for (path, _, down), T in zip(prims, times, strict=True)]
    info = {"text": "RMRL", "n_strokes": len(strokes)}
    return _Build(pieces, amp, (False, False, False), info)


def _spiral(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Archimedean spiral r = s, angle 2π n s, in (θx, θy); Z = −1 + 2 s."""
    n_turns = _float_option("n_turns", opt["n_turns"], 0.0, math.inf, lo_open=True)
    ramp = _float_option("ramp", opt["ramp"], 0.0, 0.5, lo_open=True)
    w = 2.0 * np.pi * n_turns

    def path(s: np.ndarray) -> Triple:
        a = w * s
        sin, cos = np.sin(a), np.cos(a)
        p = np.column_stack([-1.0 + 2.0 * s, s * sin, s * cos])
        ps = np.column_stack([np.full_like(s, 2.0), sin + w * s * cos, cos - w * s * sin])
        pss = np.column_stack([np.zeros_like(s), 2.0 * w * cos - w**2 * s * sin,
                               -2.0 * w * sin - w**2 * s * cos])
        return p, ps, pss

    return _Build([_path_piece(path, duration, ramp)], amp)


def _staircase(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Simultaneous steps on the three axes, ``n_steps`` up then ``n_steps`` down."""
    step = _vector_option("step", opt["step"])
    n_steps = _int_option("n_steps", opt["n_steps"], 1)
    hold = _float_option("hold", opt["hold"], 0.0, math.inf, lo_open=True)
    transition = _float_option("transition", opt["transition"], 0.0, math.inf, lo_open=True)
    settle = _float_option("settle", opt["settle"], 0.0, 1.0, hi_open=True)
    index = list(range(n_steps + 1)) + list(range(n_steps - 1, -1, -1))
    levels = [k * step for k in index]
    pieces = [_hold_piece(levels[0], hold, ("hold", 0))]
    for i in range(1, len(levels)):
        pieces.append(_min_jerk_piece(levels[i - 1], levels[i], transition, ("step", i)))
        pieces.append(_hold_piece(levels[i], hold, ("hold", i)))

    def indexed(bounds: np.ndarray, pcs: list[_Piece]) -> dict:
        plateaus, step_idx = [], []
        for i, pc in enumerate(pcs):
            k0, k1 = int(bounds[i]), int(bounds[i + 1])
            if pc.tag[0] == "hold":
                plateaus.append([k0 + int(math.ceil(settle * (k1 - k0))), k1])
            else:
                step_idx.append(k0)
        return {"plateaus": plateaus, "step_indices": step_idx}

    info = {"levels": [[float(x) for x in lv] for lv in levels], "level_index": index}
    return _Build(pieces, np.ones(3), info=info, indexed=indexed)


def _staircase_duration(opt: dict) -> float:
    n = _int_option("n_steps", opt["n_steps"], 1)
    hold = _float_option("hold", opt["hold"], 0.0, math.inf, lo_open=True)
    tr = _float_option("transition", opt["transition"], 0.0, math.inf, lo_open=True)
    return (2 * n + 1) * hold + 2 * n * tr


def _sine(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """In-phase ``sin`` on all axes, whole cycles, with a smooth phase ramp at both ends."""
    n_cycles = _int_option("n_cycles", opt["n_cycles"], 1)
    ramp = _float_option("ramp", opt["ramp"], 0.0, 0.5 * n_cycles, lo_open=True)
    w = 2.0 * np.pi * n_cycles

    def path(s: np.ndarray) -> Triple:
        a = (w * s)[:, None] * np.ones(3)
        return np.sin(a), w * np.cos(a), -(w**2) * np.sin(a)

    frequency = n_cycles / duration
    info = {"mean_frequency": frequency,
            "steady_frequency": n_cycles / (duration * (1.0 - ramp / n_cycles))}
    return _Build([_path_piece(path, duration, ramp / n_cycles)], amp, info=info)


def chirp_signal(duration: float, f0: float, f1: float, dt: float) -> np.ndarray:
    """Return the unit linear chirp ``sin(2π (f0 t + (f1 − f0) t² / (2 duration)))``.

    Parameters
    ----------
    duration : float
        Sweep duration [s], > 0.
    f0, f1 : float
        Start and end frequency [Hz], > 0.
    dt : float
        Sample period [s], > 0.

    Returns
    -------
    numpy.ndarray
        Shape (n,), ``n = round(duration / dt)``, at ``t = k dt``; starts at phase 0.
        The instantaneous frequency is ``f0 + (f1 − f0) t / duration`` [Hz].
    """
    duration = _positive("duration", duration)
    f0 = _positive("f0", f0)
    f1 = _positive("f1", f1)
    dt = _positive("dt", dt)
    t = np.arange(int(round(duration / dt))) * dt
    return np.sin(2.0 * np.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t**2))


def _chirp(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Linear chirps on one actuator at a time, mapped to the pose by ``inv(Jinv)``."""
    f0 = _positive("f0", opt["f0"])
    f1 = _positive("f1", opt["f1"])
    stroke = _positive("stroke", opt["stroke"])
    rest = _positive("rest", opt["rest"])
    taper = _float_option("taper", opt["taper"], 0.0, 0.5 * duration, lo_open=True)
    act = opt["actuator"]
    if act is None:
        actuators = [0, 1, 2]
    elif isinstance(act, (int, np.integer)) and not isinstance(act, bool) and 0 <= act <= 2:
        actuators = [int(act)]
    else:
        raise ValueError(f"actuator={_fmt(act)} must be 0, 1, 2 or None (all three in turn)")
    kin = np.linalg.inv(np.asarray(_default_params().jinv))  # pose = kin @ actuator delta

    def segment(i: int) -> PieceFn:
        direction = stroke * kin[:, i]

        def fn(tl: np.ndarray, T: float) -> Triple:
            c = 0.5 * (f1 - f0) / T
            ph = 2.0 * np.pi * (f0 * tl + c * tl**2)
            dph = 2.0 * np.pi * (f0 + 2.0 * c * tl)
            ddph = 2.0 * np.pi * 2.0 * c
            e1, de1, dde1 = _smoothstep(tl / taper)
            e2, de2, dde2 = _smoothstep((T - tl) / taper)
            e = e1 * e2
            de = de1 * e2 / taper - e1 * de2 / taper
            dde = (dde1 * e2 - 2.0 * de1 * de2 + e1 * dde2) / taper**2
            sin, cos = np.sin(ph), np.cos(ph)
            x = e * sin
            dx = de * sin + e * cos * dph
            ddx = dde * sin + 2.0 * de * cos * dph + e * (cos * ddph - sin * dph**2)
            return (x[:, None] * direction, dx[:, None] * direction,
                    ddx[:, None] * direction)

        return fn

    pieces: list[_Piece] = []
    for j, i in enumerate(actuators):
        if j > 0:
            pieces.append(_hold_piece(np.zeros(3), rest, ("rest",)))
        pieces.append(_Piece(duration, segment(i), ("chirp", i)))

    def indexed(bounds: np.ndarray, pcs: list[_Piece]) -> dict:
        segs = [{"actuator": int(pc.tag[1]), "start": int(bounds[k]), "stop": int(bounds[k + 1])}
                for k, pc in enumerate(pcs) if pc.tag[0] == "chirp"]
        return {"segments": segs}

    info = {"segment_duration": duration,
            "total_duration": len(actuators) * duration + (len(actuators) - 1) * rest}
    return _Build(pieces, np.ones(3), info=info, indexed=indexed)


def _random(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Sum of random sinusoids per axis, peak scaled to a random fraction of ``amp``."""
    n_comp = _int_option("n_components", opt["n_components"], 1)
    f_lo = _positive("min_freq", opt["min_freq"])
    f_hi = _float_option("max_freq", opt["max_freq"], f_lo, math.inf)
    min_scale = _float_option("min_scale", opt["min_scale"], 0.0, 1.0, lo_open=True)
    ramp = _float_option("ramp", opt["ramp"], 0.0, 0.5, lo_open=True)
    freq = rng.uniform(f_lo, f_hi, size=(n_comp, 3))
    phase = rng.uniform(0.0, 2.0 * np.pi, size=(n_comp, 3))
    weight = rng.uniform(0.2, 1.0, size=(n_comp, 3))
    scale = rng.uniform(min_scale, 1.0, size=3)
    w = 2.0 * np.pi * freq * duration  # rad per unit of the path parameter

    def path(s: np.ndarray) -> Triple:
        a = s[:, None, None] * w + phase  # (m, n_comp, 3)
        sin, cos = np.sin(a), np.cos(a)
        return ((weight * sin).sum(1), (weight * w * cos).sum(1),
                -(weight * w**2 * sin).sum(1))

    info = {"frequencies_hz": freq.T.tolist(), "scale": scale.tolist()}
    return _Build([_path_piece(path, duration, ramp)], amp * scale, (True, True, True), info)


_BUILDERS: dict[str, Callable[[float, np.ndarray, dict, np.random.Generator], _Build]] = {
    "star": _star, "logo": _logo, "spiral": _spiral, "staircase": _staircase,
    "sine": _sine, "chirp": _chirp, "random": _random,
}


# =============================================================== validation
def _fmt(value: Any) -> str:
    """Repr of a user value for messages, numpy types shown as plain Python."""
    if isinstance(value, (np.ndarray, np.generic)):
        return repr(value.tolist())
    return repr(value)


def _positive(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={_fmt(value)} must be a finite number > 0") from None
    if not (math.isfinite(x) and x > 0.0):
        raise ValueError(f"{name}={_fmt(value)} must be a finite number > 0")
    return x


def _float_option(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
                  hi_open: bool = False) -> float:
    lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
    msg = f"{name}={_fmt(value)} must be a number in {lb}{lo:g}, {hi:g}{rb}"
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(msg) from None
    if not math.isfinite(x) or (x <= lo if lo_open else x < lo) or (x >= hi if hi_open else x > hi):
        raise ValueError(msg)
    return x


def _int_option(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name}={_fmt(value)} must be an integer >= {lo}")
    return int(value)


def _vector_option(name: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={_fmt(value)} must be 3 finite numbers > 0 "
                         "(Z [m], theta_x [rad], theta_y [rad])") from None
    if arr.shape != (3,):
        raise ValueError(f"{name}={_fmt(value)} must have shape (3,) (Z [m], theta_x [rad], "
                         f"theta_y [rad]), got shape {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0.0)):
        raise ValueError(f"{name}={_fmt(value)} must be finite and > 0 on every axis "
                         "(Z [m], theta_x [rad], theta_y [rad])")
    return arr


def _nonnegative(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={_fmt(value)} must be a finite number >= 0 [s]") from None
    if not (math.isfinite(x) and x >= 0.0):
        raise ValueError(f"{name}={_fmt(value)} must be a finite number >= 0 [s]")
    return x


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


@lru_cache(maxsize=1)
def _default_params() -> StageParams:
    return StageParams()


# ============================================================ lead-in, dwell
def _assemble(name: str, dt: float, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray,
              lead_in: float, dwell: float, info: dict) -> Reference:
    """Prepend the minimum-jerk lead-in from the origin and the dwell, then check the range."""
    n_lead = int(round(lead_in / dt))
    n_dwell = int(round(dwell / dt))
    first = pos[0]
    if n_lead == 0 and np.any(first != 0.0):
        raise ValueError(f"lead_in={lead_in!r} s is shorter than one sample but the first "
                         f"point {first.tolist()} of reference {name!r} is not the origin; "
                         "a lead-in > 0 is needed to start from the origin at rest")
    if n_lead == 1:
        raise ValueError(f"lead_in={lead_in!r} s must be 0 or at least 2 samples of dt={dt!r}")
    parts_p, parts_v, parts_a = [], [], []
    if n_lead:
        tl = np.arange(n_lead) * dt
        p, v, a = _min_jerk_piece(np.zeros(3), first, n_lead * dt).fn(tl, n_lead * dt)
        parts_p.append(p)
        parts_v.append(v)
        parts_a.append(a)
    if n_dwell:
        parts_p.append(np.broadcast_to(first, (n_dwell, 3)))
        parts_v.append(np.zeros((n_dwell, 3)))
        parts_a.append(np.zeros((n_dwell, 3)))
    info = dict(info)
    info.update(lead_in=n_lead * dt, dwell=n_dwell * dt, dt=dt)
    ref = Reference(name=name, dt=dt, pos=np.concatenate([*parts_p, pos]),
                    vel=np.concatenate([*parts_v, vel]), acc=np.concatenate([*parts_a, acc]),
                    metric_start=n_lead + n_dwell, info=_jsonable(info))
    check_in_range(ref)
    return ref


# =================================================================== public
def make_reference(name: str, *, dt: float = 1e-4, duration: float | None = None,
                   amplitude: ArrayLike | None = None, seed: int | None = None,
                   lead_in: float = 0.5, dwell: float = 0.2, **options: Any) -> Reference:
    """Build a named reference trajectory.

    Parameters
    ----------
    name : str
        One of :data:`REFERENCE_NAMES`.
    dt : float, optional
        Sample period [s]; default 1e-4 (10 kHz).
    duration : float, optional
        Duration of the path proper [s], > 0 (lead-in and dwell come on top).
        Default per shape, :data:`DEFAULT_DURATION`: star 20, logo 40,
        spiral 30, random 5; chirp 10 *per actuator*; sine
        ``n_cycles / frequency`` (if given, ``frequency`` becomes
        ``n_cycles / duration``); staircase derived, must not be given.
    amplitude : array_like, optional
        Per-axis amplitude, shape (3,), [m, rad, rad], finite and > 0: the
        peak |pose| of the shape on each axis. Default
        :data:`DEFAULT_AMPLITUDE` (sine: 0.8 × that). Ignored by
        ``staircase`` (``step``) and ``chirp`` (``stroke``).
    seed : int, optional
        Seed of ``random`` (ignored by the other shapes). ``None`` draws fresh
        entropy; the seed used is stored in ``info["seed"]``.
    lead_in : float, optional
        Duration of the minimum-jerk move from the origin to the first point
        [s], >= 0; default 0.5.
    dwell : float, optional
        Rest on the first point before the path proper [s], >= 0; default 0.2.
    **options
        Shape-specific options (:data:`SHAPE_OPTIONS`):

        - star: ``n_loops`` (1), ``ratio`` inner/outer radius (0.382),
          ``corner`` Gaussian rounding σ as a fraction of the edge (0.1),
          ``ramp`` speed ramp fraction of the duration (0.05).
        - logo: ``lift`` pen-up Z lift as a fraction of amp_Z (0.2),
          ``ramp`` speed ramp fraction of each line/arc (0.3).
        - spiral: ``n_turns`` (3), ``ramp`` (0.05).
        - staircase: ``step`` (3,) [m, rad, rad] (20e-9, 900e-9, 900e-9),
          ``n_steps`` up then as many down (5), ``hold`` per level [s] (0.5),
          ``transition`` minimum-jerk step time [s] (5e-3), ``settle``
          fraction of each hold left out of ``info["plateaus"]`` (0.4).
        - sine: ``frequency`` mean frequency [Hz] (0.05), ``n_cycles`` (2),
          ``ramp`` phase ramp-in/out length [cycles] (0.25).
        - chirp: ``f0``, ``f1`` [Hz] (1, 250), ``actuator`` 0/1/2 or None for
          all three in turn (None), ``stroke`` actuator amplitude [m] (1e-6),
          ``rest`` between segments [s] (0.5), ``taper`` smooth amplitude
          ramp at each segment end [s] (0.2).
        - random: ``n_components`` sinusoids per axis (3), ``min_freq``,
          ``max_freq`` [Hz] (0.05, 2), ``min_scale`` lowest peak as a fraction
          of the amplitude (0.3), ``ramp`` (0.1).

    Returns
    -------
    Reference
        The sampled trajectory; every probe gap stays inside its range for
        the default :class:`~ztt_env.params.StageParams`. Index ranges in
        ``info`` are absolute and half-open ``[start, stop)``: staircase
        ``levels`` (n_levels, 3) [SI], ``plateaus`` (the settled part of each
        hold) and ``step_indices``; chirp ``segments``
        ``[{"actuator", "start", "stop"}, ...]``.

    Raises
    ------
    ValueError
        On an unknown name or option, an invalid argument or option value, or
        a trajectory that drives a probe out of its range.
    """
    if name not in _BUILDERS:
        raise ValueError(f"unknown reference name {name!r}; allowed: {', '.join(REFERENCE_NAMES)}")
    dt = _positive("dt", dt)
    lead_in = _nonnegative("lead_in", lead_in)
    dwell = _nonnegative("dwell", dwell)
    allowed = SHAPE_OPTIONS[name]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for reference {name!r}; allowed: "
                         f"{sorted(allowed)}")
    opt = {**allowed, **options}
    if amplitude is not None:
        amplitude = _vector_option("amplitude", amplitude)
    if duration is not None:
        duration = _positive("duration", duration)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                             or seed < 0):
        raise ValueError(f"seed={_fmt(seed)} must be a non-negative integer or None")
    if seed is None and name == "random":
        seed = int(np.random.SeedSequence().entropy % (2**63))

    if name == "staircase":
        if duration is not None:
            raise ValueError(f"duration={duration!r}: the staircase duration is derived from "
                             "n_steps, hold and transition; do not pass it")
        duration = _staircase_duration(opt)
    elif name == "sine":
        n_cycles = _int_option("n_cycles", opt["n_cycles"], 1)
        if duration is None:
            duration = n_cycles / _positive("frequency", opt["frequency"])
        elif "frequency" in options:
            f = _positive("frequency", options["frequency"])
            if abs(duration * f - n_cycles) > 1e-9 * n_cycles:
                raise ValueError(f"duration={duration!r} s contradicts n_cycles/frequency = "
                                 f"{n_cycles / f!r} s; give one of duration and frequency")
        opt["frequency"] = n_cycles / duration
    elif duration is None:
        duration = DEFAULT_DURATION[name]
    assert duration is not None

    if name in ("staircase", "chirp"):
        amp = None
    elif amplitude is not None:
        amp = amplitude
    else:
        amp = DEFAULT_AMPLITUDE * (_SINE_AMPLITUDE_FACTOR if name == "sine" else 1.0)
    build = _BUILDERS[name](duration, np.ones(3) if amp is None else np.asarray(amp), opt,
                            np.random.default_rng(seed))
    pos, vel, acc, bounds = _render(build.pieces, dt)
    factor = np.array(build.gain, dtype=float)
    for j in range(3):
        if build.normalise[j]:
            peak = float(np.max(np.abs(pos[:, j])))
            factor[j] /= peak if peak > 0.0 else 1.0
    pos, vel, acc = pos * factor, vel * factor, acc * factor
    info: dict[str, Any] = {
        "name": name, "duration": float(bounds[-1] * dt),
        "amplitude": None if amp is None else np.asarray(amp, dtype=float).tolist(),
        "seed": seed, "options": opt, **build.info,
    }
    offset = int(round(lead_in / dt)) + int(round(dwell / dt))
    if build.indexed is not None:
        info.update(build.indexed(bounds + offset, build.pieces))
    return _assemble(name, dt, pos, vel, acc, lead_in, dwell, info)


def from_array(pos: ArrayLike, *, dt: float | None = None, t: ArrayLike | None = None,
               name: str = "user", dt_out: float = 1e-4, lead_in: float = 0.5,
               dwell: float = 0.2) -> Reference:
    """Build a reference from a user trajectory, resampled with a C2 cubic spline.

    Parameters
    ----------
    pos : array_like
        User pose samples, shape (n, 3), [m, rad, rad] (Z, θx, θy); n >= 4.
    dt : float, optional
        Sample period of ``pos`` [s]. Give exactly one of ``dt`` and ``t``.
    t : array_like, optional
        Sample times of ``pos`` [s], shape (n,), strictly increasing.
    name : str, optional
        Name of the reference; default ``"user"``.
    dt_out : float, optional
        Sample period of the result [s]; default 1e-4.
    lead_in, dwell : float, optional
        Lead-in and dwell durations [s] as in :func:`make_reference`.

    Returns
    -------
    Reference
        ``scipy.interpolate.CubicSpline`` (clamped: zero velocity at both
        ends, so the path starts and ends at rest) evaluated on
        ``t[0] + k dt_out`` up to ``t[-1]``, with its analytic first and second
        derivatives, after the lead-in and dwell. Data that do not start and
        end at rest are bent near the ends; data with a non-zero acceleration
        there give an acceleration step at the start of the path proper.

    Raises
    ------
    ValueError
        On a wrong shape, a non-finite value (the row is named), non-increasing
        times, fewer than 4 samples, a bad ``dt``/``dt_out``, or a trajectory
        that drives a probe out of its range.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name={name!r} must be a non-empty string")
    try:
        p = np.asarray(pos, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"pos must be a numeric array of shape (n, 3): {exc}") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"pos must have shape (n, 3) (Z [m], theta_x [rad], theta_y [rad]), "
                         f"got shape {p.shape}")
    if p.shape[0] < 4:
        raise ValueError(f"pos needs at least 4 samples for a cubic spline, got {p.shape[0]}")
    bad = np.argwhere(~np.isfinite(p))
    if bad.size:
        r, c = bad[0]
        raise ValueError(f"pos has a non-finite value {float(p[r, c])!r} at row {r} "
                         f"(column {AXES[c]})")
    dt_out = _positive("dt_out", dt_out)
    if (dt is None) == (t is None):
        raise ValueError("give exactly one of dt (sample period [s]) and t (sample times [s]); "
                         f"got dt={dt!r} and t={'None' if t is None else 'an array'}")
    if dt is not None:
        tt = np.arange(p.shape[0]) * _positive("dt", dt)
    else:
        try:
            tt = np.asarray(t, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"t must be a numeric array of shape (n,): {exc}") from None
        if tt.shape != (p.shape[0],):
            raise ValueError(f"t must have shape ({p.shape[0]},) to match pos, got {tt.shape}")
        bad_t = np.flatnonzero(~np.isfinite(tt))
        if bad_t.size:
            raise ValueError(f"t has a non-finite value {float(tt[bad_t[0]])!r} at row "
                             f"{bad_t[0]}")
        steps = np.diff(tt)
        if np.any(steps <= 0.0):
            i = int(np.flatnonzero(steps <= 0.0)[0]) + 1
            raise ValueError(f"t must be strictly increasing; t[{i}]={float(tt[i])!r} <= "
                             f"t[{i - 1}]={float(tt[i - 1])!r}")
    spline = CubicSpline(tt, p, axis=0, bc_type="clamped")
    n_out = int(math.floor((tt[-1] - tt[0]) / dt_out + 1e-9)) + 1
    if n_out < 3:
        raise ValueError(f"the trajectory spans {float(tt[-1] - tt[0])!r} s, too short for "
                         f"dt_out={dt_out!r} s")
    grid = tt[0] + np.arange(n_out) * dt_out
    info = {"name": name, "source": "array", "duration": (n_out - 1) * dt_out,
            "t0": float(tt[0]), "n_samples_in": int(p.shape[0]),
            "amplitude": np.max(np.abs(p), axis=0).tolist(), "seed": None, "options": {}}
    return _assemble(name, dt_out, spline(grid), spline(grid, 1), spline(grid, 2),
                     _nonnegative("lead_in", lead_in), _nonnegative("dwell", dwell), info)


def _parse_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _check_header(path: Path, lineno: int, cells: list[str]) -> None:
    names = [c.lower() for c in cells]
    if names[0] == "t_s":
        names[0] = "t"
    if names != [c.lower() for c in _CSV_COLUMNS]:
        raise ValueError(f"{path}, line {lineno}: header {cells} does not match the expected "
                         f"columns {list(_CSV_COLUMNS)} (t [s], Z [µm], theta [µrad])")


def from_csv(path: str | Path, *, dt_out: float = 1e-4, lead_in: float = 0.5,
             dwell: float = 0.2) -> Reference:
    """Load a user trajectory from a CSV file (see :func:`from_array`).

    Parameters
    ----------
    path : str or pathlib.Path
        Comma-separated file with the columns ``t`` [s], ``Z_um`` [µm],
        ``theta_x_urad`` [µrad], ``theta_y_urad`` [µrad]. An optional first
        line naming these columns is checked; blank lines and lines starting
        with ``#`` are skipped.
    dt_out : float, optional
        Sample period of the result [s]; default 1e-4.
    lead_in, dwell : float, optional
        Lead-in and dwell durations [s].

    Returns
    -------
    Reference
        Named after the file stem, pose converted to SI.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        On a wrong column count or non-numeric cell (the line is named), a
        header with other column names, a non-finite value, and the
        :func:`from_array` errors.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"reference CSV file not found: {path}")
    rows: list[list[float]] = []
    first_content = True
    with path.open(newline="", encoding="utf-8") as fh:
        for lineno, raw in enumerate(csv.reader(fh), start=1):
            cells = [c.strip() for c in raw]
            if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
                continue
            if len(cells) != len(_CSV_COLUMNS):
                raise ValueError(f"{path}, line {lineno}: expected {len(_CSV_COLUMNS)} columns "
                                 f"({', '.join(_CSV_COLUMNS)}), got {len(cells)}")
            values = [_parse_float(text) for text in cells]
            if first_content and all(v is None for v in values):
                _check_header(path, lineno, cells)
                first_content = False
                continue
            first_content = False
            for col, text, v in zip(_CSV_COLUMNS, cells, values, strict=True):
                if v is None:
                    raise ValueError(f"{path}, line {lineno}: non-numeric value {text!r} in "
                                     f"column {col}")
                if not math.isfinite(v):
                    raise ValueError(f"{path}, line {lineno}: non-finite value {text!r} in "
                                     f"column {col}")
            rows.append([float(v) for v in values if v is not None])
    data = np.array(rows, dtype=float).reshape(-1, 4)
    if data.shape[0] < 4:
        raise ValueError(f"{path}: needs at least 4 data rows for a cubic spline, "
                         f"got {data.shape[0]}")
    ref = from_array(data[:, 1:] * 1e-6, t=data[:, 0], name=path.stem, dt_out=dt_out,
                     lead_in=lead_in, dwell=dwell)
    ref.info["source"] = str(path)
    return ref


def load_reference(spec: str | Path, **kwargs: Any) -> Reference:
    """Build a reference from a name (:func:`make_reference`) or a CSV path (:func:`from_csv`).

    Parameters
    ----------
    spec : str or pathlib.Path
        A name in :data:`REFERENCE_NAMES`, or a path to a ``.csv`` file.
    **kwargs
        Passed on: :func:`make_reference` arguments for a name; ``dt_out``,
        ``lead_in``, ``dwell`` for a CSV.

    Returns
    -------
    Reference

    Raises
    ------
    ValueError
        If ``spec`` is neither a known name nor a ``.csv`` path, or on
        arguments the target function does not accept.
    FileNotFoundError
        If the CSV file does not exist.
    """
    if isinstance(spec, str) and spec in _BUILDERS:
        return make_reference(spec, **kwargs)
    path = Path(spec)
    if path.suffix.lower() != ".csv":
        raise ValueError(f"unknown reference {str(spec)!r}: not one of "
                         f"{', '.join(REFERENCE_NAMES)} and not a path to a .csv file")
    allowed = {"dt_out", "lead_in", "dwell"}
    unknown = sorted(set(kwargs) - allowed)
    if unknown:
        raise ValueError(f"unknown argument(s) {unknown} for a CSV reference; allowed: "
                         f"{sorted(allowed)}")
    return from_csv(path, **kwargs)


def _gaps(ref: Reference | ArrayLike, params: StageParams | None) -> tuple[np.ndarray,
                                                                             StageParams]:
    params = _default_params() if params is None else params
    pos = ref.pos if isinstance(ref, Reference) else np.asarray(ref, dtype=float)
    return params.gap0 + pos @ params.probe_geometry.T, params


def probe_margin(ref: Reference | ArrayLike, params: StageParams | None = None) -> float:
    """Smallest distance of any probe gap to either end of its range [m].

    Parameters
    ----------
    ref : Reference or array_like
        A reference, or a pose series of shape (n, 3) [m, rad, rad].
    params : StageParams, optional
        Probe geometry, ``gap0`` and ``probe_range``; default ``StageParams()``.

    Returns
    -------
    float
        ``min(gap, probe_range − gap)`` over all samples and probes, with
        ``gap = gap0 + M @ q``; negative if a gap leaves ``[0, probe_range]``.
    """
    gaps, params = _gaps(ref, params)
    return float(min(gaps.min(), (params.probe_range - gaps).min()))


def check_in_range(ref: Reference | ArrayLike, params: StageParams | None = None) -> float:
    """Raise if a probe gap leaves its range; return the margin [m] otherwise.

    Parameters
    ----------
    ref : Reference or array_like
        A reference, or a pose series of shape (n, 3) [m, rad, rad].
    params : StageParams, optional
        Default ``StageParams()``.

    Returns
    -------
    float
        :func:`probe_margin`, >= 0.

    Raises
    ------
    ValueError
        Naming the reference, its per-axis peak |pose| and the worst gap.
    """
    gaps, params = _gaps(ref, params)
    margin = float(min(gaps.min(), (params.probe_range - gaps).min()))
    if margin >= 0.0:
        return margin
    worst = np.minimum(gaps, params.probe_range - gaps)
    k, probe = np.unravel_index(int(np.argmin(worst)), worst.shape)
    pos = ref.pos if isinstance(ref, Reference) else np.asarray(ref, dtype=float)
    name = ref.name if isinstance(ref, Reference) else "<array>"
    peak = np.max(np.abs(pos), axis=0)
    raise ValueError(
        f"reference {name!r} drives probe {probe + 1} out of its range: gap "
        f"{gaps[k, probe] * 1e6:.3f} µm at sample {k} is outside [0, "
        f"{params.probe_range * 1e6:g}] µm (peak |Z| {peak[0] * 1e6:.3f} µm, |theta_x| "
        f"{peak[1] * 1e6:.3f} µrad, |theta_y| {peak[2] * 1e6:.3f} µrad); reduce the amplitude")
