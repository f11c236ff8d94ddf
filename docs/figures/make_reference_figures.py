"""Draw one PNG per reference shape for docs/references.md: the θx–θy path and Z against time.

Star, logo and spiral are drawn as the test references (the packaged
calibration, ×1: what ``ztt bench``, ``ztt eval`` and ``ztt compare``
track); the other shapes with :func:`ztt_env.references.make_reference`'s
defaults; ``random`` once per ``kind`` (seed 0; the moves with the
options of :data:`ztt_env.protocol.MOVES_BAND`, 5 ms to 0.5 s each). Run from the repository root::

    python docs/figures/make_reference_figures.py

It writes ``docs/figures/reference_<shape>.png``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from ztt_env.calibration import calibrated_reference
from ztt_env.protocol import MOVES_BAND
from ztt_env.references import EVALUATION_NAMES, Reference, make_reference

HERE = Path(__file__).resolve().parent


def references() -> dict[str, tuple[Reference, str]]:
    """Return ``{file stem: (reference, caption)}`` of every figure."""
    out: dict[str, tuple[Reference, str]] = {}
    for name in EVALUATION_NAMES:
        ref = calibrated_reference(name)
        out[name] = (ref, f"{name}: test reference at ×1 ({ref.info['calibration_id']})")
    for name in ("staircase", "sine", "chirp"):
        out[name] = (make_reference(name), f"{name}: make_reference defaults")
    out["random_sines"] = (make_reference("random", seed=0),
                           "random, kind='sines' (default), seed 0: make_reference defaults")
    out["random_moves"] = (make_reference("random", seed=0, **MOVES_BAND.options()),
                           "random, kind='moves', seed 0: the options of "
                           "ztt_env.protocol.MOVES_BAND")
    return out


def draw(ref: Reference, caption: str, path: Path) -> None:
    """Draw the θx–θy path (θy across, θx up) and Z against time; mark the path proper."""
    p = ref.pos * 1e6  # µm, µrad
    k0 = ref.metric_start
    fig, (ax_path, ax_z) = plt.subplots(1, 2, figsize=(10, 4),
                                        gridspec_kw={"width_ratios": [1, 1.4]})
    ax_path.plot(p[:k0, 2], p[:k0, 1], color="0.6", lw=0.8, label="lead-in")
    ax_path.plot(p[k0:, 2], p[k0:, 1], color="C0", lw=0.8, label="path proper")
    ax_path.plot(p[k0, 2], p[k0, 1], "o", color="C1", ms=4, label="start of the path")
    ax_path.set_xlabel("θy [µrad]")
    ax_path.set_ylabel("θx [µrad]")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.legend(fontsize=7, loc="best")
    ax_path.set_title("θx–θy path", fontsize=10)
    ax_z.plot(ref.t, p[:, 0], color="C0", lw=0.8)
    ax_z.axvline(ref.t[k0], color="C1", ls=":", lw=1.0, label="start of the path proper")
    ax_z.set_xlabel("t [s]")
    ax_z.set_ylabel("Z [µm]")
    ax_z.legend(fontsize=7, loc="best")
    ax_z.set_title(f"Z against time ({ref.duration:.4g} s, {ref.n_steps} samples)", fontsize=10)
    fig.suptitle(caption, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    """Write every figure into the directory of this script."""
    plt.switch_backend("agg")
    for stem, (ref, caption) in references().items():
        path = HERE / f"reference_{stem}.png"
        draw(ref, caption, path)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
