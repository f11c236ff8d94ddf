"""The compiled closed loop (plant and one control law in one numba loop), written once.

One kernel, :func:`closed_loop`, serves every closed-loop use: a whole
reference with every sample recorded (:func:`ztt_env.loop.simulate`), a batch
with running metrics only (:func:`ztt_env.loop.simulate_batch`), and a chunk of
``n`` steps with a held added effort (the Gymnasium env's
``control_decimation``, :func:`closed_loop_window`). The law is this module's
import of ``step`` and ``observe`` (the interface: :mod:`ztt_env.loop.zero_law`);
:func:`ztt_env.loop.codegen.loop_module` writes a copy of this file that
imports another law's, so each law gets its own compiled loop, cached on disk,
in which its step is inlined like any other function.

A batch's members are the rows ``idx`` of its arrays: a batch of several laws
runs one kernel per law on its own members. Packed parameters ``cp`` (per
plant, at least the law's ``N_PARAMS``) and controller state ``cs`` (per
plant: the header of :mod:`ztt_env.loop.kernels`, then the law's ``N_STATE``
entries from ``S_LAW``).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from ztt_env.loop.kernels import (
    A_DIVERGED,
    A_MAX_MEAS,
    A_MAX_TRUE,
    A_MAXU,
    A_N,
    A_PROBE,
    A_SAT,
    A_SSE_MEAS,
    A_SSE_TRUE,
    A_SSU,
    N_ACC,
    S_DHAT,
    S_LAW,
    S_SATPREV,
    S_UBASE,
    series_at,
    use_phased,
)

# the law: the one import codegen rebinds (its copy of this file imports another law's)
from ztt_env.loop.zero_law import N_PARAMS as LAW_N_PARAMS
from ztt_env.loop.zero_law import N_STATE as LAW_N_STATE
from ztt_env.loop.zero_law import observe as law_observe
from ztt_env.loop.zero_law import step as law_step
from ztt_env.plant.kernel import (
    FLAG_PROBE,
    FLAG_SAT,
    load_state,
    params_row,
    params_tuple,
    step_core,
    store_state,
)
from ztt_env.plant.state import PlantState

__all__ = ["closed_loop", "closed_loop_serial", "closed_loop_phased", "closed_loop_window",
           "law_params", "law_state", "store_law_state", "py_step", "py_observe",
           "LAW_N_PARAMS", "LAW_N_STATE"]


@njit(cache=True, inline="always")
def law_params(cp: np.ndarray, i: int) -> tuple:
    """Return the law's packed parameters of plant ``i`` (row of ``cp``) as a tuple."""
    return to_fixed_tuple(cp[i, :LAW_N_PARAMS], LAW_N_PARAMS)


@njit(cache=True, inline="always")
def law_state(cs: np.ndarray, i: int) -> tuple:
    """Return the law's state of plant ``i`` (``cs[i, S_LAW:]``) as a tuple."""
    return to_fixed_tuple(cs[i, S_LAW:S_LAW + LAW_N_STATE], LAW_N_STATE)


@njit(cache=True, inline="always")
def store_law_state(cs: np.ndarray, i: int, s: tuple) -> None:
    """Write the law's state tuple ``s`` back into ``cs[i, S_LAW:]``."""
    for j in range(LAW_N_STATE):
        cs[i, S_LAW + j] = s[j]


@njit(cache=True, error_model="numpy")
def closed_loop_serial(idx: np.ndarray, pp: np.ndarray, st: PlantState, cp: np.ndarray,
                       cs: np.ndarray, ref_pos: np.ndarray, ref_vel: np.ndarray,
                       ref_acc: np.ndarray, ref_idx: np.ndarray, k0: np.ndarray, n_steps: int,
                       added: np.ndarray, disturbance: np.ndarray, metric_start: np.ndarray,
                       guard: float, acc: np.ndarray, rec_q_true: np.ndarray,
                       rec_q_meas: np.ndarray, rec_u: np.ndarray, rec_volts: np.ndarray,
                       rec_flags: np.ndarray, rec_dhat: np.ndarray) -> None:
    """:func:`closed_loop` one plant after the other, state in registers over the run."""
    # stays whole: a plant's and its law's state live in registers over the whole run;
    # split into functions they would go through memory at every sample
    rec = rec_q_true.shape[1] > 0
    rec_all = rec_u.shape[1] > 0  # the effort, volts, flags and estimate too, not only poses
    t_ref = ref_pos.shape[1]
    la = np.empty(N_ACC)  # local copy of one plant's accumulators
    for i in idx:
        if acc[i, A_DIVERGED] != 0.0:
            continue
        pv = params_tuple(pp[i])
        p = law_params(cp, i)
        s = law_state(cs, i)
        sx = load_state(st, i)
        rs = st.rng[i]
        ub = (cs[i, S_UBASE], cs[i, S_UBASE + 1], cs[i, S_UBASE + 2])
        dh = (cs[i, S_DHAT], cs[i, S_DHAT + 1], cs[i, S_DHAT + 2])
        sp = cs[i, S_SATPREV]
        ri = ref_idx[i]
        ms = metric_start[i]
        for j in range(N_ACC):
            la[j] = acc[i, j]
        for k in range(n_steps):
            kr = k0[i] + k
            if kr >= t_ref:
                kr = t_ref - 1
            r0 = ref_pos[ri, kr, 0]
            r1 = ref_pos[ri, kr, 1]
            r2 = ref_pos[ri, kr, 2]
            q0 = sx[15]
            q1 = sx[16]
            q2 = sx[17]
            q = (q0, q1, q2)
            qd = (sx[18], sx[19], sx[20])
            u, ub, dh, s = law_step(p, s, q, qd, (r0, r1, r2),
                                    (ref_vel[ri, kr, 0], ref_vel[ri, kr, 1], ref_vel[ri, kr, 2]),
                                    (ref_acc[ri, kr, 0], ref_acc[ri, kr, 1], ref_acc[ri, kr, 2]),
                                    sp, ref_pos, ri, kr)
            u0 = u[0] + series_at(added, i, k, 0)
            u1 = u[1] + series_at(added, i, k, 1)
            u2 = u[2] + series_at(added, i, k, 2)
            in_win = kr >= ms
            if in_win:
                em = q0 - r0
                et = sx[0] - r0
                la[A_SSE_MEAS] += em * em
                la[A_SSE_TRUE] += et * et
                la[A_MAX_MEAS] = max(la[A_MAX_MEAS], abs(em))
                la[A_MAX_TRUE] = max(la[A_MAX_TRUE], abs(et))
                em = q1 - r1
                et = sx[1] - r1
                la[A_SSE_MEAS + 1] += em * em
                la[A_SSE_TRUE + 1] += et * et
                la[A_MAX_MEAS + 1] = max(la[A_MAX_MEAS + 1], abs(em))
                la[A_MAX_TRUE + 1] = max(la[A_MAX_TRUE + 1], abs(et))
                em = q2 - r2
                et = sx[2] - r2
                la[A_SSE_MEAS + 2] += em * em
                la[A_SSE_TRUE + 2] += et * et
                la[A_MAX_MEAS + 2] = max(la[A_MAX_MEAS + 2], abs(em))
                la[A_MAX_TRUE + 2] = max(la[A_MAX_TRUE + 2], abs(et))
                la[A_SSU] += u0 * u0
                la[A_SSU + 1] += u1 * u1
                la[A_SSU + 2] += u2 * u2
                la[A_MAXU] = max(la[A_MAXU], abs(u0))
                la[A_MAXU + 1] = max(la[A_MAXU + 1], abs(u1))
                la[A_MAXU + 2] = max(la[A_MAXU + 2], abs(u2))
                la[A_N] += 1.0
            if rec:
                rec_q_true[i, k, 0] = sx[0]
                rec_q_true[i, k, 1] = sx[1]
                rec_q_true[i, k, 2] = sx[2]
                rec_q_meas[i, k, 0] = q0
                rec_q_meas[i, k, 1] = q1
                rec_q_meas[i, k, 2] = q2
            if rec_all:
                rec_dhat[i, k, 0] = dh[0]
                rec_dhat[i, k, 1] = dh[1]
                rec_dhat[i, k, 2] = dh[2]
                rec_u[i, k, 0] = u0
                rec_u[i, k, 1] = u1
                rec_u[i, k, 2] = u2
            sx, rs, f = step_core(pv, sx, rs, u0 + series_at(disturbance, i, k, 0),
                                  u1 + series_at(disturbance, i, k, 1),
                                  u2 + series_at(disturbance, i, k, 2))
            s = law_observe(p, s, q, qd, (u0, u1, u2))
            sp = 1.0 if (f & FLAG_SAT) else 0.0
            if in_win:
                if f & FLAG_SAT:
                    la[A_SAT] += 1.0
                if f & FLAG_PROBE:
                    la[A_PROBE] += 1.0
            if rec_all:
                rec_volts[i, k, 0] = sx[6]
                rec_volts[i, k, 1] = sx[7]
                rec_volts[i, k, 2] = sx[8]
                rec_flags[i, k] = f
            if not (abs(sx[0] - r0) <= guard and abs(sx[1] - r1) <= guard
                    and abs(sx[2] - r2) <= guard):
                la[A_DIVERGED] = 1.0
                break
        store_state(st, i, sx)
        st.rng[i] = rs
        store_law_state(cs, i, s)
        for ax in range(3):
            cs[i, S_UBASE + ax] = ub[ax]
            cs[i, S_DHAT + ax] = dh[ax]
        cs[i, S_SATPREV] = sp
        for j in range(N_ACC):
            acc[i, j] = la[j]


@njit(cache=True, error_model="numpy")
def _law_phase(idx: np.ndarray, k: int, st: PlantState, cp: np.ndarray, cs: np.ndarray,
               ref_pos: np.ndarray, ref_vel: np.ndarray, ref_acc: np.ndarray,
               ref_idx: np.ndarray, k0: np.ndarray, added: np.ndarray,
               metric_start: np.ndarray, acc: np.ndarray, uu: np.ndarray,
               rec_q_true: np.ndarray, rec_q_meas: np.ndarray, rec_u: np.ndarray,
               rec_dhat: np.ndarray) -> None:
    """Phase 1 of :func:`closed_loop_phased` at sample ``k``: every member's law and records.

    ``uu`` (n_envs, 3) receives each member's total effort [effort units].
    """
    rec = rec_q_true.shape[1] > 0
    rec_all = rec_u.shape[1] > 0
    t_ref = ref_pos.shape[1]
    for i in idx:
        if acc[i, A_DIVERGED] != 0.0:
            continue
        kr = min(k0[i] + k, t_ref - 1)
        ri = ref_idx[i]
        q = (st.q_meas[i, 0], st.q_meas[i, 1], st.q_meas[i, 2])
        qd = (st.vel[i, 0], st.vel[i, 1], st.vel[i, 2])
        u, ub, dh, s = law_step(
            law_params(cp, i), law_state(cs, i), q, qd,
            (ref_pos[ri, kr, 0], ref_pos[ri, kr, 1], ref_pos[ri, kr, 2]),
            (ref_vel[ri, kr, 0], ref_vel[ri, kr, 1], ref_vel[ri, kr, 2]),
            (ref_acc[ri, kr, 0], ref_acc[ri, kr, 1], ref_acc[ri, kr, 2]),
            cs[i, S_SATPREV], ref_pos, ri, kr)
        store_law_state(cs, i, s)
        for ax in range(3):
            cs[i, S_UBASE + ax] = ub[ax]
            cs[i, S_DHAT + ax] = dh[ax]
            uu[i, ax] = u[ax] + series_at(added, i, k, ax)
        if kr >= metric_start[i]:
            for ax in range(3):
                r = ref_pos[ri, kr, ax]
                em = st.q_meas[i, ax] - r
                et = st.x[i, ax] - r
                acc[i, A_SSE_MEAS + ax] += em * em
                acc[i, A_SSE_TRUE + ax] += et * et
                acc[i, A_MAX_MEAS + ax] = max(acc[i, A_MAX_MEAS + ax], abs(em))
                acc[i, A_MAX_TRUE + ax] = max(acc[i, A_MAX_TRUE + ax], abs(et))
            for ax in range(3):
                ua = uu[i, ax]
                acc[i, A_SSU + ax] += ua * ua
            for ax in range(3):
                acc[i, A_MAXU + ax] = max(acc[i, A_MAXU + ax], abs(uu[i, ax]))
            acc[i, A_N] += 1.0
        if rec:
            for ax in range(3):
                rec_q_true[i, k, ax] = st.x[i, ax]
                rec_q_meas[i, k, ax] = st.q_meas[i, ax]
        if rec_all:
            for ax in range(3):
                rec_dhat[i, k, ax] = cs[i, S_DHAT + ax]
                rec_u[i, k, ax] = uu[i, ax]


@njit(cache=True, error_model="numpy")
def _plant_phase(idx: np.ndarray, k: int, pp: np.ndarray, st: PlantState, cp: np.ndarray,
                 cs: np.ndarray, ref_pos: np.ndarray, ref_idx: np.ndarray, k0: np.ndarray,
                 disturbance: np.ndarray, metric_start: np.ndarray, guard: float,
                 acc: np.ndarray, uu: np.ndarray, rec_volts: np.ndarray,
                 rec_flags: np.ndarray) -> None:
    """Phase 2 of :func:`closed_loop_phased` at sample ``k``: plant step, observer, guard."""
    rec = rec_volts.shape[1] > 0
    t_ref = ref_pos.shape[1]
    for i in idx:
        if acc[i, A_DIVERGED] != 0.0:
            continue
        pv = params_row(pp, i)
        sx = load_state(st, i)
        u0 = uu[i, 0]
        u1 = uu[i, 1]
        u2 = uu[i, 2]
        sx2, rs, f = step_core(pv, sx, st.rng[i], u0 + series_at(disturbance, i, k, 0),
                               u1 + series_at(disturbance, i, k, 1),
                               u2 + series_at(disturbance, i, k, 2))
        st.rng[i] = rs
        store_state(st, i, sx2)
        s = law_observe(law_params(cp, i), law_state(cs, i), (sx[15], sx[16], sx[17]),
                        (sx[18], sx[19], sx[20]), (u0, u1, u2))
        store_law_state(cs, i, s)
        cs[i, S_SATPREV] = 1.0 if (f & FLAG_SAT) else 0.0
        kr = min(k0[i] + k, t_ref - 1)
        if kr >= metric_start[i]:
            if f & FLAG_SAT:
                acc[i, A_SAT] += 1.0
            if f & FLAG_PROBE:
                acc[i, A_PROBE] += 1.0
        if rec:
            rec_volts[i, k, 0] = sx2[6]
            rec_volts[i, k, 1] = sx2[7]
            rec_volts[i, k, 2] = sx2[8]
            rec_flags[i, k] = f
        ri = ref_idx[i]
        if not (abs(sx2[0] - ref_pos[ri, kr, 0]) <= guard
                and abs(sx2[1] - ref_pos[ri, kr, 1]) <= guard
                and abs(sx2[2] - ref_pos[ri, kr, 2]) <= guard):
            acc[i, A_DIVERGED] = 1.0


@njit(cache=True, error_model="numpy")
def closed_loop_phased(idx: np.ndarray, pp: np.ndarray, st: PlantState, cp: np.ndarray,
                       cs: np.ndarray, ref_pos: np.ndarray, ref_vel: np.ndarray,
                       ref_acc: np.ndarray, ref_idx: np.ndarray, k0: np.ndarray, n_steps: int,
                       added: np.ndarray, disturbance: np.ndarray, metric_start: np.ndarray,
                       guard: float, acc: np.ndarray, rec_q_true: np.ndarray,
                       rec_q_meas: np.ndarray, rec_u: np.ndarray, rec_volts: np.ndarray,
                       rec_flags: np.ndarray, rec_dhat: np.ndarray) -> None:
    """:func:`closed_loop` sample by sample across the batch, in two phases.

    For each sample, first every plant's control law (the ``tanh`` calls of
    independent plants overlap on the CPU), then every plant's step. Each plant
    does exactly the operations of :func:`closed_loop_serial` in the same
    order, so the numbers are identical; only the interleaving differs.
    """
    uu = np.empty((pp.shape[0], 3))
    for k in range(n_steps):
        _law_phase(idx, k, st, cp, cs, ref_pos, ref_vel, ref_acc, ref_idx, k0, added,
                   metric_start, acc, uu, rec_q_true, rec_q_meas, rec_u, rec_dhat)
        _plant_phase(idx, k, pp, st, cp, cs, ref_pos, ref_idx, k0, disturbance, metric_start,
                     guard, acc, uu, rec_volts, rec_flags)


@njit(cache=True, error_model="numpy")
def closed_loop(idx: np.ndarray, pp: np.ndarray, st: PlantState, cp: np.ndarray,
                cs: np.ndarray, ref_pos: np.ndarray, ref_vel: np.ndarray, ref_acc: np.ndarray,
                ref_idx: np.ndarray, k0: np.ndarray, n_steps: int, added: np.ndarray,
                disturbance: np.ndarray, metric_start: np.ndarray, guard: float,
                acc: np.ndarray, rec_q_true: np.ndarray, rec_q_meas: np.ndarray,
                rec_u: np.ndarray, rec_volts: np.ndarray, rec_flags: np.ndarray,
                rec_dhat: np.ndarray) -> None:
    """Run plants ``idx`` of a batch and their law in closed loop for ``n_steps`` samples.

    Parameters
    ----------
    idx : numpy.ndarray of int64, shape (n_members,)
        The rows of the batch's arrays that run this law.
    pp : numpy.ndarray, shape (n_envs, N_PARAMS)
        Packed plant parameters.
    st : PlantState
        Plant state, advanced in place.
    cp : numpy.ndarray, shape (n_envs, >= LAW_N_PARAMS)
        Packed law parameters.
    cs : numpy.ndarray, shape (n_envs, >= S_LAW + LAW_N_STATE)
        Controller state, advanced in place.
    ref_pos, ref_vel, ref_acc : numpy.ndarray, shape (n_refs, T, 3)
        Reference trajectories (SI). Plant ``i`` follows reference
        ``ref_idx[i]`` from sample ``k0[i]`` on; past ``T`` the last sample is held.
    ref_idx, k0 : numpy.ndarray of int64, shape (n_envs,)
    n_steps : int
        Samples to run.
    added : numpy.ndarray, shape (n_envs, R, 3)
        Effort added to the law's: ``R == 0`` none, ``R == 1`` held over the
        chunk, ``R == n_steps`` one per sample. The law knows it (its
        ``observe`` sees the total effort).
    disturbance : numpy.ndarray, shape (n_envs, D, 3)
        Effort added at the plant input that the law does not know (same
        ``D`` convention as ``added``).
    metric_start : numpy.ndarray of int64, shape (n_envs,)
        Reference index from which samples enter the running metrics ``acc``.
    guard : float
        A plant whose true error exceeds ``guard`` (or is not finite) stops and
        is marked diverged.
    acc : numpy.ndarray, shape (n_envs, N_ACC)
        Running metrics, accumulated (not reset) here.
    rec_q_true, rec_q_meas, rec_u, rec_volts, rec_dhat : numpy.ndarray
        Shape (n_envs, n_steps, 3) to record every sample, or (n_envs, 0, 3)
        to record nothing; the poses alone when ``rec_u``, ``rec_volts``,
        ``rec_dhat`` and ``rec_flags`` are empty. Row ``k`` holds the pose at
        ``t_k`` and the effort over ``[t_k, t_{k+1})``.
    rec_flags : numpy.ndarray of int8, shape (n_envs, n_steps) or (n_envs, 0)
    """
    if not use_phased(idx.shape[0], n_steps):
        closed_loop_serial(idx, pp, st, cp, cs, ref_pos, ref_vel, ref_acc, ref_idx, k0,
                           n_steps, added, disturbance, metric_start, guard, acc, rec_q_true,
                           rec_q_meas, rec_u, rec_volts, rec_flags, rec_dhat)
    else:
        closed_loop_phased(idx, pp, st, cp, cs, ref_pos, ref_vel, ref_acc, ref_idx, k0,
                           n_steps, added, disturbance, metric_start, guard, acc, rec_q_true,
                           rec_q_meas, rec_u, rec_volts, rec_flags, rec_dhat)


# inlined into its caller: a call level more costs about 1 µs per env step (its 20 array
# arguments handed on once more), a sixth of a single env's compiled step
@njit(cache=True, error_model="numpy", inline="always")
def closed_loop_window(idx: np.ndarray, pp: np.ndarray, st: PlantState, cp: np.ndarray,
                       cs: np.ndarray, ref_pos: np.ndarray, ref_vel: np.ndarray,
                       ref_acc: np.ndarray, ref_idx: np.ndarray, k0: np.ndarray, n_steps: int,
                       added: np.ndarray, guard: float, acc: np.ndarray) -> None:
    """:func:`closed_loop` over one agent step's window: a held added effort, nothing recorded.

    No disturbance, every sample of the window in the running metrics
    ``acc`` (the caller decides which windows count), no records. The
    arguments are those of :func:`closed_loop`; ``added`` has shape
    (n_envs, 1, 3) [effort units].
    """
    n = pp.shape[0]
    none3 = np.zeros((n, 0, 3))  # no disturbance, no records
    closed_loop(idx, pp, st, cp, cs, ref_pos, ref_vel, ref_acc, ref_idx, k0, n_steps, added,
                none3, np.zeros(n, dtype=np.int64), guard, acc, none3, none3, none3, none3,
                np.zeros((n, 0), dtype=np.int8), none3)


@njit(cache=True, error_model="numpy")
def py_step(cp: np.ndarray, cs: np.ndarray, q: np.ndarray, qd: np.ndarray, r: np.ndarray,
            rd: np.ndarray, rdd: np.ndarray, u: np.ndarray) -> None:
    """One sample of the law for a controller called from Python.

    Parameters
    ----------
    cp : numpy.ndarray, shape (1, LAW_N_PARAMS)
        Packed law parameters.
    cs : numpy.ndarray, shape (1, S_LAW + LAW_N_STATE)
        Controller state, advanced in place exactly as the closed loop advances it.
    q, qd, r, rd, rdd : numpy.ndarray, shape (3,)
        Measured pose, velocity estimate, reference position, velocity and
        acceleration (SI).
    u : numpy.ndarray, shape (3,)
        Output: the law's effort [effort units].
    """
    ref_pos = r.reshape(1, 1, 3)  # the reference known: this sample
    ua, ub, dh, s = law_step(law_params(cp, 0), law_state(cs, 0), (q[0], q[1], q[2]),
                             (qd[0], qd[1], qd[2]), (r[0], r[1], r[2]), (rd[0], rd[1], rd[2]),
                             (rdd[0], rdd[1], rdd[2]), cs[0, S_SATPREV], ref_pos, 0, 0)
    store_law_state(cs, 0, s)
    for ax in range(3):
        cs[0, S_UBASE + ax] = ub[ax]
        cs[0, S_DHAT + ax] = dh[ax]
        u[ax] = ua[ax]


@njit(cache=True, error_model="numpy")
def py_observe(cp: np.ndarray, cs: np.ndarray, q: np.ndarray, qd: np.ndarray,
               u: np.ndarray) -> None:
    """Advance the law's state in ``cs`` (1, ...) after a sample, as the closed loop does.

    ``q, qd`` (3,) are the measured pose and velocity the law saw, ``u`` (3,)
    the total effort applied over the sample.
    """
    s = law_observe(law_params(cp, 0), law_state(cs, 0), (q[0], q[1], q[2]),
                    (qd[0], qd[1], qd[2]), (u[0], u[1], u[2]))
    store_law_state(cs, 0, s)
