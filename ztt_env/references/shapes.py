"""The named shapes (star, logo, spiral, staircase, sine, chirp, random): :func:`make_reference`."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from ztt_env.params import DEFAULT_DT
from ztt_env.references.container import (
    _AXES_SI,
    DEFAULT_AMPLITUDE,
    DEFAULT_DURATION,
    REFERENCE_NAMES,
    SHAPE_OPTIONS,
    Reference,
)
from ztt_env.references.ranges import _default_params
from ztt_env.references.timing import (
    PathFn,
    PieceFn,
    Triple,
    _assemble,
    _Build,
    _hold_piece,
    _line,
    _min_jerk_piece,
    _path_piece,
    _Piece,
    _render,
    _smoothstep,
)
from ztt_env.validation import check_choice, check_int, check_keys, check_number, check_vector, fmt

__all__ = ["make_reference", "chirp_signal", "logo_proportion"]

_SINE_AMPLITUDE_FACTOR = 0.8
#: A sine's duration times its frequency may differ from ``n_cycles`` by this fraction.
_CYCLES_RTOL = 1e-9
_LETTER_WIDTH = 0.6  # logo letters: width and gap in units of the letter height
_LETTER_GAP = 0.3


def _star(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Five-pointed star, Gaussian-rounded corners, Z +1 at outer and −1 at inner points."""
    n_loops = check_int("n_loops", opt["n_loops"], 1)
    ratio = check_number("ratio", opt["ratio"], 0.0, 1.0, lo_open=True, hi_open=True)
    corner = check_number("corner", opt["corner"], 0.0, 0.5, lo_open=True)
    ramp = check_number("ramp", opt["ramp"], 0.0, 0.5, lo_open=True)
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


def logo_proportion() -> float:
    """Return the logo's letter height over the width of its row R M R L, from its strokes.

    Returns
    -------
    float
        Height over width of the strokes' bounding box (about 0.30), the
        logo's own θx:θy proportion (half-range over half-range).
    """
    u, v = [], []
    for stroke in _letters():
        for prim in stroke:
            if prim[0] == "line":
                u += [prim[1][0], prim[2][0]]
                v += [prim[1][1], prim[2][1]]
            else:  # ("arc", centre, (ru, rv), a0, a1): u = cu + ru cos a, v = cv + rv sin a
                (cu, cv), (ru, rv), a0, a1 = prim[1:]
                a = np.linspace(a0, a1, 721)
                u += list(cu + ru * np.cos(a))
                v += list(cv + rv * np.sin(a))
    return float((max(v) - min(v)) / (max(u) - min(u)))


def _logo(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Write RMRL as pen strokes, each line/arc traced rest to rest, Z lift on pen-up."""
    lift = check_number("lift", opt["lift"], 0.0, 1.0)
    ramp = check_number("ramp", opt["ramp"], 0.0, 0.5, lo_open=True)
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
    n_turns = check_number("n_turns", opt["n_turns"], 0.0, math.inf, lo_open=True)
    ramp = check_number("ramp", opt["ramp"], 0.0, 0.5, lo_open=True)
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
    step = check_vector("step", opt["step"], positive=True, what=_AXES_SI)
    n_steps = check_int("n_steps", opt["n_steps"], 1)
    hold = check_number("hold", opt["hold"], 0.0, math.inf, lo_open=True)
    transition = check_number("transition", opt["transition"], 0.0, math.inf, lo_open=True)
    settle = check_number("settle", opt["settle"], 0.0, 1.0, hi_open=True)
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
    n = check_int("n_steps", opt["n_steps"], 1)
    hold = check_number("hold", opt["hold"], 0.0, math.inf, lo_open=True)
    tr = check_number("transition", opt["transition"], 0.0, math.inf, lo_open=True)
    return (2 * n + 1) * hold + 2 * n * tr


def _sine(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """In-phase ``sin`` on all axes, whole cycles, with a smooth phase ramp at both ends."""
    n_cycles = check_int("n_cycles", opt["n_cycles"], 1)
    ramp = check_number("ramp", opt["ramp"], 0.0, 0.5 * n_cycles, lo_open=True)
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
    duration = check_number("duration", duration, 0.0, lo_open=True)
    f0 = check_number("f0", f0, 0.0, lo_open=True)
    f1 = check_number("f1", f1, 0.0, lo_open=True)
    dt = check_number("dt", dt, 0.0, lo_open=True)
    t = np.arange(int(round(duration / dt))) * dt
    return np.sin(2.0 * np.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t**2))


def _chirp(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Linear chirps on one actuator at a time, mapped to the pose by ``inv(Jinv)``."""
    f0 = check_number("f0", opt["f0"], 0.0, lo_open=True)
    f1 = check_number("f1", opt["f1"], 0.0, lo_open=True)
    stroke = check_number("stroke", opt["stroke"], 0.0, lo_open=True)
    rest = check_number("rest", opt["rest"], 0.0, lo_open=True)
    taper = check_number("taper", opt["taper"], 0.0, 0.5 * duration, lo_open=True)
    act = opt["actuator"]
    if act is None:
        actuators = [0, 1, 2]
    elif isinstance(act, (int, np.integer)) and not isinstance(act, bool) and 0 <= act <= 2:
        actuators = [int(act)]
    else:
        raise ValueError(f"actuator={fmt(act)} must be 0, 1, 2 or None (all three in turn)")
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


def _random_moves(duration: float, amp: np.ndarray, f_lo: float, f_hi: float,
                  min_scale: float, rng: np.random.Generator) -> _Build:
    """Rest-to-rest moves per axis to random levels, each followed by a random rest.

    Each move is a quintic smoothstep from the current level to one drawn
    uniformly in [-1, 1] (then the axis is scaled so that its peak is a random
    fraction of ``amp``), lasting ``1 / f`` with ``f`` log-uniform in
    ``[f_lo, f_hi]`` [Hz], and followed by a rest uniform in [0, 2] times the
    move's duration. The first move starts at 0; a move that would not end by
    ``duration`` is not made (the first one is shortened to fit). Time runs
    linearly (no speed ramp: every move starts and ends at rest).
    """
    scale = rng.uniform(min_scale, 1.0, size=3)
    knots = []  # per axis: (start, end) in units of the path parameter, (from, to)
    n_moves = []
    for _ in range(3):
        start, end, frm, to = [], [], [], []
        t, level = 0.0, 0.0
        while t < duration:
            move = 1.0 / math.exp(rng.uniform(math.log(f_lo), math.log(f_hi)))  # [s]
            target = rng.uniform(-1.0, 1.0)
            if t + move > duration:
                if start:
                    break
                move = duration
            start.append(t / duration)
            end.append((t + move) / duration)
            frm.append(level)
            to.append(target)
            level = target
            t += move * (1.0 + rng.uniform(0.0, 2.0))
        knots.append(tuple(np.asarray(x) for x in (start, end, frm, to)))
        n_moves.append(len(start))

    def path(s: np.ndarray) -> Triple:
        out = np.empty((3, s.size, 3))
        for k, (s0, s1, a, b) in enumerate(knots):
            i = np.clip(np.searchsorted(s0, s, side="right") - 1, 0, len(s0) - 1)
            span = s1[i] - s0[i]
            h, dh, ddh = _smoothstep((s - s0[i]) / span)
            d = b[i] - a[i]
            out[0, :, k] = a[i] + d * h
            out[1, :, k] = d * dh / span
            out[2, :, k] = d * ddh / span**2
        return out[0], out[1], out[2]

    def fn(tl: np.ndarray, span: float) -> Triple:  # linear time: s = t / duration
        p, ps, pss = path(tl / span)
        return p, ps / span, pss / span**2

    info = {"kind": "moves", "n_moves": n_moves, "scale": scale.tolist()}
    return _Build([_Piece(duration, fn)], amp * scale, (True, True, True), info)


def _random(duration: float, amp: np.ndarray, opt: dict, rng: np.random.Generator) -> _Build:
    """Random curves: a sum of sinusoids per axis (``kind="sines"``) or rest-to-rest moves.

    The peak of each axis is scaled to a random fraction of ``amp``.
    """
    kind = check_choice("kind", opt["kind"], ("sines", "moves"))
    n_comp = check_int("n_components", opt["n_components"], 1)
    f_lo = check_number("min_freq", opt["min_freq"], 0.0, lo_open=True)
    f_hi = check_number("max_freq", opt["max_freq"], f_lo, math.inf)
    spacing = check_choice("spacing", opt["spacing"], ("linear", "log"))
    min_scale = check_number("min_scale", opt["min_scale"], 0.0, 1.0, lo_open=True)
    ramp = check_number("ramp", opt["ramp"], 0.0, 0.5, lo_open=True)
    if kind == "moves":
        return _random_moves(duration, amp, f_lo, f_hi, min_scale, rng)
    if spacing == "log":  # the same draws as "linear", mapped to log-uniform frequencies
        freq = np.exp(rng.uniform(math.log(f_lo), math.log(f_hi), size=(n_comp, 3)))
    else:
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


def _checked(name: str, dt: float, lead_in: float, dwell: float, options: dict[str, Any],
             amplitude: ArrayLike | None, duration: float | None, seed: int | None
             ) -> tuple[float, float, float, dict[str, Any], Any, float | None, int | None]:
    """Check the arguments of :func:`make_reference`; the options with their defaults."""
    check_choice("reference name", name, REFERENCE_NAMES)
    dt = check_number("dt", dt, 0.0, lo_open=True)
    lead_in = check_number("lead_in", lead_in, 0.0, unit="s")
    dwell = check_number("dwell", dwell, 0.0, unit="s")
    allowed = SHAPE_OPTIONS[name]
    check_keys(options, allowed, "option(s)", f" for reference {name!r}")
    opt = {**allowed, **options}
    if amplitude is not None:
        amplitude = check_vector("amplitude", amplitude, positive=True, what=_AXES_SI)
    if duration is not None:
        duration = check_number("duration", duration, 0.0, lo_open=True)
    if seed is not None:
        seed = check_int("seed", seed, 0)
    if seed is None and name == "random":
        seed = int(np.random.SeedSequence().entropy % (2**63))
    return dt, lead_in, dwell, opt, amplitude, duration, seed


def make_reference(name: str, *, dt: float = DEFAULT_DT, duration: float | None = None,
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
        - random: ``kind`` ``"sines"`` (a sum of ``n_components`` sinusoids
          per axis, 3, of frequencies in [``min_freq``, ``max_freq``], uniform
          with ``spacing="linear"`` or log-uniform with ``spacing="log"``)
          or ``"moves"`` (rest-to-rest quintic moves to random levels, each
          lasting ``1/f`` with ``f`` log-uniform in [``min_freq``,
          ``max_freq``] and followed by a rest of up to twice that;
          ``n_components``, ``spacing`` and ``ramp`` unused) ("sines"),
          ``min_freq``, ``max_freq`` [Hz] (0.05, 2), ``spacing`` ("linear"),
          ``min_scale`` lowest peak as a fraction of the amplitude (0.3),
          ``ramp`` (0.1).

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
    dt, lead_in, dwell, opt, amplitude, duration, seed = _checked(
        name, dt, lead_in, dwell, options, amplitude, duration, seed)
    duration = _path_duration(name, duration, opt, options)
    amp = _amplitude(name, amplitude)
    build = _BUILDERS[name](duration, np.ones(3) if amp is None else np.asarray(amp), opt,
                            np.random.default_rng(seed))
    pos, vel, acc, bounds = _render(build.pieces, dt)
    factor = _scale(build, pos)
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


def _path_duration(name: str, duration: float | None, opt: dict[str, Any],
                   given: dict[str, Any]) -> float:
    """Return the duration of a shape's path proper [s]; the sine's ``opt["frequency"]`` follows.

    Parameters
    ----------
    name : str
        The shape.
    duration : float or None
        The duration asked for [s] (checked > 0), or None for the shape's default.
    opt : dict
        The shape's options with their defaults; for the sine, ``frequency``
        is set to ``n_cycles / duration`` [Hz].
    given : dict
        The options the caller gave (the sine's ``frequency`` may be one).

    Raises
    ------
    ValueError
        A duration given for the staircase (it is derived), or a sine given
        both a duration and a frequency that disagree.
    """
    if name == "staircase":
        if duration is not None:
            raise ValueError(f"duration={duration!r}: the staircase duration is derived from "
                             "n_steps, hold and transition; do not pass it")
        return _staircase_duration(opt)
    if name == "sine":
        n_cycles = check_int("n_cycles", opt["n_cycles"], 1)
        if duration is None:
            duration = n_cycles / check_number("frequency", opt["frequency"], 0.0, lo_open=True)
        elif "frequency" in given:
            f = check_number("frequency", given["frequency"], 0.0, lo_open=True)
            if abs(duration * f - n_cycles) > _CYCLES_RTOL * n_cycles:
                raise ValueError(f"duration={duration!r} s contradicts n_cycles/frequency = "
                                 f"{n_cycles / f!r} s; give one of duration and frequency")
        opt["frequency"] = n_cycles / duration
        return duration
    return DEFAULT_DURATION[name] if duration is None else duration


def _amplitude(name: str, amplitude: np.ndarray | None) -> np.ndarray | None:
    """Return a shape's per-axis amplitude [m, rad, rad], or None for the staircase and chirp.

    Those two set their size by their own options (``step``, ``stroke``);
    the others take ``amplitude`` (checked) or :data:`DEFAULT_AMPLITUDE` (the
    sine :data:`_SINE_AMPLITUDE_FACTOR` times that).
    """
    if name in ("staircase", "chirp"):
        return None
    if amplitude is not None:
        return amplitude
    return DEFAULT_AMPLITUDE * (_SINE_AMPLITUDE_FACTOR if name == "sine" else 1.0)


def _scale(build: _Build, pos: np.ndarray) -> np.ndarray:
    """Return the per-axis factor of a rendered shape: its gain, over its peak where normalised.

    Parameters
    ----------
    build : _Build
        The shape's pieces, gain (3,) and which axes are normalised.
    pos : numpy.ndarray, shape (n, 3)
        The rendered path before scaling.

    Returns
    -------
    numpy.ndarray, shape (3,)
        ``gain / max|pos|`` on a normalised axis (``gain`` if its peak is 0),
        ``gain`` on the others.
    """
    factor = np.array(build.gain, dtype=float)
    for j in range(3):
        if build.normalise[j]:
            peak = float(np.max(np.abs(pos[:, j])))
            factor[j] /= peak if peak > 0.0 else 1.0
    return factor
