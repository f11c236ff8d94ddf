"""Timing pieces of a reference: rest-to-rest time scalings, pieces, rendering, lead-in.

A trajectory is a list of :class:`_Piece` (a duration and a function of local
time giving pose, velocity and acceleration), rendered on the sample grid by
:func:`_render`; :func:`_assemble` prepends the minimum-jerk lead-in from the
origin and the dwell and checks the probe range.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ztt_env.references.container import Reference, _jsonable
from ztt_env.references.ranges import check_in_range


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
