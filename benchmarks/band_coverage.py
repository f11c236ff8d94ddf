"""The test shapes' motion content beside the training band that covers it (docs/model.md §7).

For star, logo and spiral as calibrated at every speed of
``ztt_env.protocol.TEST_SPEEDS``, per axis: the median (f50) and 95 % (f95)
frequency of the reference velocity's energy, the peak velocity and
acceleration, and the bands of ``SPEED_BANDS`` (and the agents' moves band)
that cover it (``ztt_env.protocol.band_covers``: f50 in the band's frequency
range, peak velocity and acceleration at most the 95th percentile of the
band's curves). All of it comes from the reference trajectories alone: no
controller runs. Then, per band, the spread (5th–95th percentile) of the same
quantities over 200 training curves, and the inverse-model amplifier voltage
(``v_bias + A (m p̈ + c ṗ + k p)`` with the nominal model) of the test
shapes and of the bands' curves, against the amplifier's 0–100 V, and the
references' probe margin. Prints tables; asserts nothing
(``tests/test_protocol.py`` does). Usage: ``python benchmarks/band_coverage.py``.
"""

from __future__ import annotations

import numpy as np

from ztt_env import StageParams, nominal_model
from ztt_env.calibration import calibrated_reference, default_calibration
from ztt_env.metrics import DISPLAY_SCALE
from ztt_env.paper import AXES
from ztt_env.plant.packing import allocation_matrix
from ztt_env.protocol import (
    BANDS_WITH_MOVES,
    MOVES_BAND,
    SPEED_BANDS,
    TEST_REFERENCES,
    TEST_SPEEDS,
    band_content,
    band_coverage,
    band_references,
    reference_seeds,
)
from ztt_env.references import probe_margin, reference_content

N_CURVES = 200
UNIT = ("µm", "µrad", "µrad")


def inverse_model_volts(ref) -> tuple[float, float]:
    """Lowest and highest actuator voltage the nominal inverse model needs on ``ref`` [V]."""
    nm, p = nominal_model(), StageParams()
    u = nm.m * ref.acc + nm.c * ref.vel + nm.k * ref.pos
    v = p.v_bias + u @ allocation_matrix(p).T
    return float(v.min()), float(v.max())


def amplitude(band) -> str:
    """The band's peak as a percentage of the default amplitude (one, or Z/θx/θy)."""
    a = np.atleast_1d(np.asarray(band.amplitude, dtype=float)) * 100
    return "/".join(f"{x:g}" for x in a) + " %"


def main() -> None:
    """Print the coverage table, the bands' spreads and the range checks."""
    cal = default_calibration()
    bands = BANDS_WITH_MOVES
    spreads = [band_content(b, N_CURVES, seed=99) for b in bands]
    print(f"calibration {cal.get('calibration_id')}; bands' spreads over {N_CURVES} training "
          "curves each (1 s path, 0.3 s lead-in, 0.1 s dwell)\n")
    print("| test curve | axis | f50 [Hz] | f95 [Hz] | peak velocity | "
          "peak acceleration | covered by (speed bands; moves) |")
    print("|---|---|---:|---:|---:|---:|---|")
    uncovered = []
    volts = []
    for name in TEST_REFERENCES:
        for k in TEST_SPEEDS:
            ref = calibrated_reference(name, speed=k)
            c = reference_content(ref)
            cover = band_coverage(spreads, c)
            volts.append((f"{name} x{k:g}", *inverse_model_volts(ref), probe_margin(ref)))
            for ax in range(3):
                speed = [n for n in cover[ax] if n != MOVES_BAND.name]
                moves = MOVES_BAND.name in cover[ax]
                if not speed:
                    uncovered.append(f"{name} x{k:g} {AXES[ax]}")
                print(f"| {name} x{k:g} | {AXES[ax]} | {c.f50[ax]:.3g} | {c.f95[ax]:.3g} | "
                      f"{c.peak_velocity[ax] * DISPLAY_SCALE:.3g} {UNIT[ax]}/s | "
                      f"{c.peak_acceleration[ax] * DISPLAY_SCALE:.3g} {UNIT[ax]}/s² | "
                      f"{', '.join(speed) or 'NONE'}{'; moves' if moves else ''} |")
    print(f"\nuncovered by the speed bands: {', '.join(uncovered) or 'none'}; the highest band "
          f"frequency is {max(b.max_freq for b in SPEED_BANDS):g} Hz\n")
    print("| band | kind | frequencies [Hz] | peak (of 12 µm / 370 / 220 µrad) | axis | "
          "f50 5–95 % [Hz] | peak velocity 5–95 % [µm/s, µrad/s] | "
          "peak acceleration 5–95 % [µm/s², µrad/s²] |")
    print("|---|---|---|---|---|---:|---:|---:|")
    for bc in spreads:
        b = bc.band
        for ax in range(3):
            kind = b.kind + (f", {b.spacing}" if b.kind == "sines" else "")
            print(f"| {b.name} | {kind} | {b.min_freq:g}–{b.max_freq:g} | "
                  f"{amplitude(b)} × U({b.min_scale:g}, 1) | {AXES[ax]} | "
                  f"{bc.f50[0, ax]:.3g}–{bc.f50[1, ax]:.3g} | "
                  f"{bc.peak_velocity[0, ax] * DISPLAY_SCALE:.3g}–"
                  f"{bc.peak_velocity[1, ax] * DISPLAY_SCALE:.3g} | "
                  f"{bc.peak_acceleration[0, ax] * DISPLAY_SCALE:.3g}–"
                  f"{bc.peak_acceleration[1, ax] * DISPLAY_SCALE:.3g} |")
    print("\nInverse-model amplifier voltage (nominal model, no controller) against 0–100 V, "
          "and the probe margin of the reference (smallest distance of a gap to either end of "
          "its 0–50 µm range):\n")
    print("| curve | lowest [V] | highest [V] | probe margin [µm] |")
    print("|---|---:|---:|---:|")
    for label, lo, hi, margin in volts:
        print(f"| {label} | {lo:.1f} | {hi:.1f} | {margin * DISPLAY_SCALE:.2f} |")
    seeds = reference_seeds("train", N_CURVES, 99)
    for b in bands:
        refs = band_references("train", seeds, duration=1.0, bands=[b], lead_in=0.3, dwell=0.1)
        v = np.array([inverse_model_volts(r) for r in refs])
        m = min(probe_margin(r) for r in refs)
        print(f"| band {b.name} ({N_CURVES} curves) | {v[:, 0].min():.1f} | {v[:, 1].max():.1f} "
              f"| {m * DISPLAY_SCALE:.2f} |")


if __name__ == "__main__":
    main()
