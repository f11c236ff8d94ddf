"""The bits of the per-sample flag word the plant reports (one definition for every layer).

The compiled plant (:mod:`ztt_env.plant.kernel`), the closed loop
(:mod:`ztt_env.loop.loop_kernels`) and the metrics (:mod:`ztt_env.metrics`) all read
these; this module imports nothing, so the metrics need not load numba.
"""

from __future__ import annotations

__all__ = ["FLAG_SAT", "FLAG_PROBE"]

#: Bit set in a step's flags when an amplifier output was clipped.
FLAG_SAT = 1
#: Bit set when a probe gap left ``[0, probe_range]`` (reading clipped).
FLAG_PROBE = 2
