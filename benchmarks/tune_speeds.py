"""Speeds of the test shapes (from their definitions) beside the tuner's training bands.

The reasoning behind :data:`tuning.objective.BANDS` (docs/tuning.md): for
star, logo and spiral as calibrated at ×1 and ×5, the per-axis RMS speed of
the reference and the frequency below which 95 % of its velocity's energy
lies, computed from the reference trajectories alone (no controller, no
result); for each training band, the 5th–95th percentile of the same
quantities over 200 curves. Prints a table; asserts nothing.
"""

from __future__ import annotations

import numpy as np

from tuning.objective import BANDS, DEFAULT_DURATION, DEFAULT_DWELL, DEFAULT_LEAD_IN
from ztt_env.calibration import calibrated_reference, default_calibration
from ztt_env.metrics import ZERO_GUARD
from ztt_env.protocol import TEST_REFERENCES, TEST_SPEEDS, random_references, reference_seeds

UNITS = np.array([1e6, 1e6, 1e6])  # m/s -> µm/s, rad/s -> µrad/s


def speed_and_band(ref) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis RMS speed (µm/s, µrad/s) and 95 %-energy frequency of the velocity [Hz]."""
    v = ref.vel[ref.metric_start:]
    f = np.fft.rfftfreq(len(v), ref.dt)
    f95 = []
    for ax in range(3):
        p = np.abs(np.fft.rfft(v[:, ax])) ** 2
        c = np.cumsum(p) / max(p.sum(), ZERO_GUARD)
        f95.append(f[min(np.searchsorted(c, 0.95), len(f) - 1)])
    return np.sqrt(np.mean(v**2, axis=0)) * UNITS, np.array(f95)


def main() -> None:
    """Print the table."""
    cal = default_calibration()
    print(f"calibration {cal.get('calibration_id')}")
    print(f"{'curve':28s} {'RMS speed Z, θx, θy [µm/s, µrad/s]':>40s} {'f95 [Hz]':>22s}")
    for name in TEST_REFERENCES:
        for k in TEST_SPEEDS:
            s, f = speed_and_band(calibrated_reference(name, speed=k))
            print(f"{name + f' x{k:g}':28s} {np.array2string(s, precision=2):>40s} "
                  f"{np.array2string(f, precision=2):>22s}")
    seeds = reference_seeds("train", 200, 99)
    for i, band in enumerate(BANDS):
        refs = random_references("train", seeds, duration=DEFAULT_DURATION,
                                 lead_in=DEFAULT_LEAD_IN, dwell=DEFAULT_DWELL, **band.options())
        sp = np.array([speed_and_band(r)[0] for r in refs])
        lo, hi = np.percentile(sp, 5, axis=0), np.percentile(sp, 95, axis=0)
        label = f"band {i} {band.min_freq:g}-{band.max_freq:g} Hz x{band.amplitude:g}"
        print(f"{label:28s} {np.array2string(lo, precision=2):>19s}.."
              f"{np.array2string(hi, precision=2):<20s}")


if __name__ == "__main__":
    main()
