"""The identification experiment: actuator voltages that excite what a twin's fit needs.

One experiment, played open loop on the stage (docs/twin.md), in five segments:

1. ``rest``: the bias on every actuator; what the probes read is the sensor noise (and
   the zero pose the fit refers the data to).
2. ``multisine``: a periodic random-phase multisine on the three actuators at once, on
   interleaved frequency lines (actuator ``a`` on lines ``k`` with ``k mod 3 == a``), so
   one record gives every column of the 3×3 frequency response: the modes, the static
   gains and the coupling. Its first period fades in and its last fades out; neither,
   nor the second (the modes' transient), is averaged.
3. ``hysteresis``: slow (1 Hz) large-signal cycles at three growing amplitudes, as a
   rotating tilt (the actuators 120° apart, the direction in which the probes allow the
   largest voltages) and then in phase (a Z motion, smaller), so every actuator's
   Bouc–Wen variable runs through loops of several sizes and both signs and α, β and γ
   are identifiable (Ismail, Ikhouane and Rodellar, 2009, §5: a periodic input with
   reversals at several amplitudes).
4. ``validation``: band-limited random voltages on the three actuators, a signal of
   another kind that the fit never uses; the report's validation fit is computed on it.
5. ``end``: back to the bias.

The segment boundaries are a function of the record's length alone
(:func:`segments`), so ``ztt identify`` finds them in a recorded run without a
sidecar file. Every signal starts and ends at the bias and stays inside the amplifier
range; the amplitudes keep every probe inside its range on plants whose gains are up to
30 % above the paper's (checked by ``tests/test_twin.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ztt_env.params import StageParams
from ztt_env.validation import check_int, check_range

__all__ = ["Experiment", "design_experiment", "segments", "multisine_lines",
           "DEFAULT_DURATION_S", "DURATION_RANGE_S", "DEFAULT_AMPLITUDE_V",
           "AMPLITUDE_RANGE_V", "MULTISINE_PERIOD_S", "MULTISINE_BAND_HZ", "SEGMENTS"]

#: Stage time of the default experiment [s].
DEFAULT_DURATION_S = 30.0
#: Allowed stage time of an experiment [s].
DURATION_RANGE_S: tuple[float, float] = (15.0, 600.0)
#: Peak deviation from the bias of the largest rotating-tilt cycle, per actuator [V].
DEFAULT_AMPLITUDE_V = 6.0
#: Allowed ``--amplitude`` [V]: above 8 V a probe leaves its range on the paper's stage.
AMPLITUDE_RANGE_V: tuple[float, float] = (0.5, 8.0)
#: Period of the multisine [s] (its frequency resolution is the inverse).
MULTISINE_PERIOD_S = 1.0
#: Band of the multisine's lines [Hz]: around the modes (113–185 Hz) with room for
#: stages whose modes are ±20 % off the paper's.
MULTISINE_BAND_HZ: tuple[float, float] = (2.0, 600.0)
#: The segments in order.
SEGMENTS: tuple[str, ...] = ("rest", "multisine", "hysteresis", "validation", "end")

# Fractions of the record (the multisine and hysteresis segments are rounded to whole
# periods of their signals).
_REST_FRAC = 0.06
_MS_FRAC = 0.30
_HYST_FRAC = 0.36
_VAL_FRAC = 0.22
_HYST_PERIOD_S = 1.0
_HYST_LEVELS = (1.0 / 3.0, 2.0 / 3.0, 1.0)  # of the amplitude, rotating tilt
_Z_LEVELS = (0.25, 0.45)  # of the amplitude, in phase (the probes allow less in Z)
_VAL_BAND_HZ = 60.0
_VAL_PEAK = 0.55  # of the amplitude


@dataclass(frozen=True)
class Experiment:
    """An identification experiment's voltages and segments.

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Sample times [s], ``k * dt``.
    volts : numpy.ndarray, shape (n, 3)
        Actuator voltages, bias included [V].
    dt : float
        Sample period [s].
    bounds : dict of str to (int, int)
        Sample range ``[start, stop)`` of each segment of :data:`SEGMENTS`.
    amplitude : float
        Peak deviation of the largest hysteresis cycle [V].
    seed : int
        Seed of the multisine phases and the validation signal.
    """

    t: np.ndarray
    volts: np.ndarray
    dt: float
    bounds: dict[str, tuple[int, int]]
    amplitude: float
    seed: int


def segments(n: int, dt: float) -> dict[str, tuple[int, int]]:
    """Return the segments of an experiment of ``n`` samples at ``dt``.

    Parameters
    ----------
    n : int
        Number of samples of the record.
    dt : float
        Sample period [s].

    Returns
    -------
    dict of str to (int, int)
        ``[start, stop)`` sample indices of each segment of :data:`SEGMENTS`, in order and
        contiguous, covering ``0 .. n``.

    Raises
    ------
    ValueError
        If the record is shorter than the shortest experiment.
    """
    duration = n * dt
    lo, hi = DURATION_RANGE_S
    if not lo - 1e-9 <= duration <= hi + 1e-9:
        raise ValueError(f"an identification record of {n} samples ({duration:g} s) is "
                         f"outside the experiment's length; allowed: {lo:g} to {hi:g} s")
    per_ms = int(round(MULTISINE_PERIOD_S / dt))
    per_h = int(round(_HYST_PERIOD_S / dt))
    n_rest = int(round(_REST_FRAC * n))
    n_ms = max(5, int(_MS_FRAC * n) // per_ms) * per_ms
    n_cycles = len(_HYST_LEVELS) + len(_Z_LEVELS)
    n_h = max(n_cycles, int(_HYST_FRAC * n) // per_h) // n_cycles * n_cycles * per_h
    n_val = int(round(_VAL_FRAC * n))
    edges = np.cumsum([0, n_rest, n_ms, n_h, n_val])
    if edges[-1] >= n - int(round(0.2 / dt)):
        raise ValueError(f"an identification record of {n} samples is too short for its "
                         "segments")
    out = {name: (int(edges[i]), int(edges[i + 1])) for i, name in enumerate(SEGMENTS[:-1])}
    out["end"] = (int(edges[-1]), n)
    return out


def multisine_lines(dt: float) -> np.ndarray:
    """Return the multisine's lines per actuator, shape (3, n_lines) [periods per period].

    Line ``k`` is the frequency ``k / MULTISINE_PERIOD_S``; actuator ``a`` carries the
    lines ``k`` of :data:`MULTISINE_BAND_HZ` with ``k mod 3 == a`` (the same count each).
    """
    lo = int(math.ceil(MULTISINE_BAND_HZ[0] * MULTISINE_PERIOD_S))
    hi = int(math.floor(MULTISINE_BAND_HZ[1] * MULTISINE_PERIOD_S))
    k = np.arange(lo, hi + 1)
    per = [k[k % 3 == a] for a in range(3)]
    m = min(len(x) for x in per)
    return np.stack([x[:m] for x in per])


def _fade(n: int) -> np.ndarray:
    """Raised-cosine ramp from 0 to 1 over ``n`` samples."""
    return 0.5 - 0.5 * np.cos(np.pi * np.arange(n) / max(n, 1))


def _multisine(n: int, dt: float, peak: float, rng: np.random.Generator) -> np.ndarray:
    """Periodic random-phase multisine, shape (n, 3), scaled to ``peak`` [V]; end periods faded."""
    per = int(round(MULTISINE_PERIOD_S / dt))
    lines = multisine_lines(dt)
    t = np.arange(per) * dt
    one = np.zeros((per, 3))
    for a in range(3):
        ph = rng.uniform(0.0, 2.0 * np.pi, size=lines.shape[1])
        one[:, a] = np.cos(2.0 * np.pi * np.outer(t, lines[a] / MULTISINE_PERIOD_S)
                           + ph).sum(axis=1)
    one *= peak / np.abs(one).max()
    out = np.tile(one, (n // per, 1))
    out[:per] *= _fade(per)[:, None]
    out[-per:] *= _fade(per)[::-1, None]
    return out


def _cycles(n: int, dt: float, amplitude: float) -> np.ndarray:
    """Return the hysteresis cycles, shape (n, 3) [V]: rotating tilt, then in phase, 1 Hz."""
    per = int(round(_HYST_PERIOD_S / dt))
    levels = [(lv, True) for lv in _HYST_LEVELS] + [(lv, False) for lv in _Z_LEVELS]
    reps = n // per // len(levels)
    s = np.arange(reps * per) * dt / _HYST_PERIOD_S  # cycles
    blocks = []
    for lv, rotating in levels:
        a = lv * amplitude
        shift = (np.arange(3) * 2.0 * np.pi / 3.0) if rotating else np.zeros(3)
        # the envelope starts and ends each level at the bias; the shift turns the tilt
        blocks.append(a * np.sin(2.0 * np.pi * s[:, None] - shift[None, :])
                      * _envelope(len(s), per)[:, None])
    return np.concatenate(blocks)


def _envelope(n: int, per: int) -> np.ndarray:
    """1 in the middle, raised-cosine ramps of half a period at both ends."""
    e = np.ones(n)
    r = per // 2
    e[:r] = _fade(r)
    e[n - r:] = _fade(r)[::-1]
    return e


def _band_limited(n: int, dt: float, peak: float, rng: np.random.Generator) -> np.ndarray:
    """Random voltages band-limited to ``_VAL_BAND_HZ``, shape (n, 3), faded in and out [V]."""
    f = np.fft.rfftfreq(n, dt)
    spec = (rng.normal(size=(len(f), 3)) + 1j * rng.normal(size=(len(f), 3)))
    spec[(f < 0.5) | (f > _VAL_BAND_HZ)] = 0.0
    x = np.fft.irfft(spec, n=n, axis=0)
    x *= _envelope(n, int(round(0.5 / dt)))[:, None]
    return x * (peak / np.abs(x).max())


def design_experiment(duration: float = DEFAULT_DURATION_S,
                      amplitude: float = DEFAULT_AMPLITUDE_V, seed: int = 0,
                      params: StageParams | None = None) -> Experiment:
    """Return the identification experiment's voltages.

    Parameters
    ----------
    duration : float, optional
        Stage time [s], in :data:`DURATION_RANGE_S`; default 30.
    amplitude : float, optional
        Peak deviation from the bias of the largest rotating-tilt cycle [V], in
        :data:`AMPLITUDE_RANGE_V`; default 6. The multisine's peak is a third of it.
    seed : int, optional
        Seed of the multisine's phases and of the validation signal; default 0.
    params : StageParams, optional
        The stage the experiment is for (its ``dt``, bias and amplifier range); default
        the paper's.

    Returns
    -------
    Experiment
    """
    p = StageParams() if params is None else params
    duration = check_range("duration", duration, *DURATION_RANGE_S, unit="s")
    amplitude = check_range("amplitude", amplitude, *AMPLITUDE_RANGE_V, unit="V")
    seed = check_int("seed", seed, 0, 2**32 - 1)
    n = int(round(duration / p.dt))
    bounds = segments(n, p.dt)
    rng = np.random.default_rng(seed)
    dv = np.zeros((n, 3))
    a, b = bounds["multisine"]
    dv[a:b] = _multisine(b - a, p.dt, amplitude / 3.0, rng)
    a, b = bounds["hysteresis"]
    cyc = _cycles(b - a, p.dt, amplitude)
    dv[a:a + len(cyc)] = cyc
    a, b = bounds["validation"]
    dv[a:b] = _band_limited(b - a, p.dt, _VAL_PEAK * amplitude, rng)
    volts = p.v_bias + dv
    if volts.min() < p.v_min or volts.max() > p.v_max:
        raise ValueError(f"amplitude={amplitude:g} V leaves the amplifier range "
                         f"[{p.v_min:g}, {p.v_max:g}] V about the bias {p.v_bias:g} V")
    return Experiment(t=np.arange(n) * p.dt, volts=volts, dt=p.dt, bounds=bounds,
                      amplitude=amplitude, seed=seed)
