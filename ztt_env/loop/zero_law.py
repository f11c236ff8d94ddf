"""The zero law: no effort (the added effort is the whole effort), and the law interface.

Every law is a module like this one (docs/extending.md):

- ``N_PARAMS``, ``N_STATE``: the lengths of its packed parameter row and of
  its state (numbers of floats; either may be 0);
- ``step(p, s, q, qd, r, rd, rdd, sat, ref_pos, ri, kr) -> (u, ub, dh, s)``:
  one sample of the law, compiled (``@njit``). ``p`` and ``s`` are tuples of
  ``N_PARAMS`` and ``N_STATE`` floats; ``q, qd, r, rd, rdd`` are 3-tuples of
  the measured pose [m, rad], its velocity estimate [m/s, rad/s] and the
  reference's position, velocity and acceleration (SI); ``sat`` is 1.0 if an
  amplifier clipped on the last sample; ``ref_pos`` (n_refs, T, 3), ``ri``
  and ``kr`` are the whole reference, its row and the current sample (for a
  law that looks ahead). It returns the effort ``u``, the base effort ``ub``
  and disturbance estimate ``dh`` it reports (3-tuples each, effort units;
  the env observes them) and the new state;
- ``observe(p, s, q, qd, u) -> s``: after the plant step, with the total
  effort ``u`` applied over the sample (the law's plus any added effort) and
  the ``q, qd`` the step saw.

The compiled loop (:mod:`ztt_env.loop.loop_kernels`) imports this module's
``step`` and ``observe``; :mod:`ztt_env.loop.codegen` writes the same loop
for any other law. A small ``step`` is inlined into the loop by LLVM; a
large one (a packed row of many floats, say over 40) should be compiled with
``@njit(inline="always")``: a call copies its tuples at every sample.
"""

from __future__ import annotations

from numba import njit

from ztt_env.loop.kernels import ZERO3

__all__ = ["N_PARAMS", "N_STATE", "step", "observe"]

N_PARAMS = 0
N_STATE = 0


@njit(cache=True)
def step(p: tuple, s: tuple, q: tuple, qd: tuple, r: tuple, rd: tuple, rdd: tuple, sat: float,
         ref_pos: object, ri: int, kr: int) -> tuple:
    """Return zero effort, zero base effort and estimate, and the (empty) state."""
    return ZERO3, ZERO3, ZERO3, s


@njit(cache=True)
def observe(p: tuple, s: tuple, q: tuple, qd: tuple, u: tuple) -> tuple:
    """Return the (empty) state unchanged."""
    return s
