"""Reference trajectories of the ZΘxΘy stage (docs/model.md §4).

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
    Seeded sums of random sinusoids (or rest-to-rest moves) for training;
    never an evaluation shape.

:func:`reference_content` gives the motion content of any reference (the
frequencies of its velocity's energy, its peak velocity and acceleration per
axis), from the trajectory alone.

User trajectories enter through :func:`from_array` and :func:`from_csv`;
:func:`load_reference` accepts either a name or a CSV path.
"""

from __future__ import annotations

from ztt_env.references.container import (
    DEFAULT_AMPLITUDE,
    DEFAULT_DURATION,
    EVALUATION_NAMES,
    REFERENCE_NAMES,
    SHAPE_OPTIONS,
    Reference,
)
from ztt_env.references.content import Content, reference_content, velocity_frequency
from ztt_env.references.files import from_array, from_csv, load_reference
from ztt_env.references.ranges import check_in_range, probe_margin
from ztt_env.references.shapes import chirp_signal, make_reference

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
    "Content",
    "reference_content",
    "velocity_frequency",
]
