"""Closed-loop runs of controllers on the simulated stage (one compiled call each)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from types import ModuleType
from typing import Any

import numpy as np

from ztt_env.loop import kernels as K
from ztt_env.loop.accumulators import accumulated_metrics
from ztt_env.loop.codegen import loop_module
from ztt_env.loop.controller import Controller
from ztt_env.metrics import TrackingMetrics, tracking_metrics
from ztt_env.params import DT_TOLERANCE, StageParams
from ztt_env.plant.api import check_series, resolve_seeds
from ztt_env.plant.kernel import reset_plant
from ztt_env.plant.packing import pack_batch
from ztt_env.plant.state import PlantState, empty_state
from ztt_env.references import Reference

__all__ = ["ClosedLoopResult", "BatchResult", "LoopBatch", "simulate", "simulate_batch",
           "DEFAULT_GUARD"]

#: True-pose error beyond which a run is declared diverged and stopped [m or rad].
DEFAULT_GUARD = 1e-3


def _ref_arrays(ref: Reference) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.ascontiguousarray(ref.pos[None]), np.ascontiguousarray(ref.vel[None]),
            np.ascontiguousarray(ref.acc[None]))


class LoopBatch:
    """Plants and controllers of a batch, with their state, stepped in closed loop.

    This is the low-level object the runners and the Gymnasium env share: it
    owns packed parameters and explicit state and advances them through each
    law's compiled loop (:func:`ztt_env.loop.codegen.loop_module`): the
    members of one law form a group, and each group runs its law's kernel on
    its rows of the batch's arrays.

    Parameters
    ----------
    params : sequence of StageParams, length n_envs
    controllers : sequence of Controller, length n_envs
    seeds : numpy.ndarray of uint64, shape (n_envs,)
        Generator states (see :func:`ztt_env.plant.api.resolve_seeds`).

    Attributes
    ----------
    cp : numpy.ndarray, shape (n_envs, max N_PARAMS of the laws)
        Packed law parameters, one row per member (zeros past its law's own).
    cs : numpy.ndarray, shape (n_envs, S_LAW + max N_STATE of the laws)
        Controller state: the loop's header (:mod:`ztt_env.loop.kernels`), then
        the law's.
    groups : list of (module, numpy.ndarray of int64)
        Each law's compiled loop and the rows of its members (a property).
    """

    def __init__(self, params: Sequence[StageParams], controllers: Sequence[Controller],
                 seeds: np.ndarray) -> None:
        if len(params) != len(controllers):
            raise ValueError(f"{len(params)} plants but {len(controllers)} controllers")
        self.n_envs = len(params)
        self.pp = pack_batch(list(params))
        self.cs = np.zeros((self.n_envs, K.S_LAW))
        self.set_controllers(controllers)
        self.st: PlantState = empty_state(self.n_envs)
        self.acc = np.zeros((self.n_envs, K.N_ACC))
        self._empty3 = np.zeros((self.n_envs, 0, 3))
        self._empty2 = np.zeros((self.n_envs, 0), dtype=np.int8)
        self.reset_all(seeds)

    def set_controllers(self, controllers: Sequence[Controller]) -> None:
        """Pack one controller per member and group the members by law.

        The state is not touched (but widened, zeroed, if a new law needs more
        of it): call :meth:`reset_all` before a new run.
        """
        if len(controllers) != self.n_envs:
            raise ValueError(f"{len(controllers)} controllers for a batch of {self.n_envs}")
        packed: dict[int, np.ndarray] = {}  # each object packed once
        laws: dict[str, list[int]] = {}
        for i, c in enumerate(controllers):
            if id(c) not in packed:
                packed[id(c)] = c.pack()
            laws.setdefault(c.law, []).append(i)
        width = max(packed[id(c)].shape[0] for c in controllers) if controllers else 0
        self.cp = np.zeros((self.n_envs, width))
        for i, c in enumerate(controllers):
            row = packed[id(c)]
            self.cp[i, :row.shape[0]] = row
        first = {c.law: c for c in reversed(controllers)}  # a controller of each law
        # the controller, not its law's name, is kept: a law built by codegen is rebuilt
        # by name in another process (a pickled batch), from the controller
        self._members = [(first[law], np.array(rows, dtype=np.int64))
                         for law, rows in laws.items()]
        self._groups: list[tuple[ModuleType, np.ndarray]] | None = None
        n_state = K.S_LAW + max((c.law_module().N_STATE for c, _ in self._members), default=0)
        if self.cs.shape[1] != n_state:
            self.cs = np.zeros((self.n_envs, n_state))

    @property
    def groups(self) -> list[tuple[ModuleType, np.ndarray]]:
        """Each law's compiled loop (:func:`ztt_env.loop.codegen.loop_module`) and its rows."""
        if self._groups is None:
            self._groups = [(loop_module(c.law), rows) for c, rows in self._members]
        return self._groups

    def __getstate__(self) -> dict[str, Any]:
        """Return the state to pickle: all but the loop modules (found again on use)."""
        return {**self.__dict__, "_groups": None}

    def reset_all(self, seeds: np.ndarray) -> None:
        """Reset every plant (at rest, zero pose) and controller with new generator states."""
        self.st.rng[:] = seeds
        for i in range(self.n_envs):
            self.reset_one(i)

    def reset_one(self, i: int, seed_state: np.uint64 | None = None,
                  packed_params: np.ndarray | None = None) -> None:
        """Reset plant and controller ``i``; optionally reseed and swap its parameters."""
        if packed_params is not None:
            self.pp[i] = packed_params
        if seed_state is not None:
            self.st.rng[i] = seed_state
        reset_plant(self.pp, self.st, i)
        self.cs[i] = 0.0
        self.acc[i] = 0.0

    def run(self, ref_pos: np.ndarray, ref_vel: np.ndarray, ref_acc: np.ndarray,
            ref_idx: np.ndarray, k0: np.ndarray, n_steps: int, added: np.ndarray,
            metric_start: np.ndarray, guard: float = DEFAULT_GUARD,
            record: bool | str = False,
            disturbance: np.ndarray | None = None,
            into: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray] | None:
        """Advance every member by ``n_steps`` samples (see ``loop_kernels.closed_loop``).

        ``added`` (n_envs, R, 3) is the effort added to each member's law
        (its observer sees it) [effort units]. ``record``: True records every array,
        ``"poses"`` the true and measured pose alone (6 of the 15 values a sample
        records). ``into``: the record of an earlier call of the same ``n_steps`` and
        ``record``, zeroed and written over (a chunked run then allocates, and faults in,
        its record's memory once); any other is not used.

        Returns
        -------
        dict or None
            With ``record``: arrays ``q_true, q_meas, effort, volts, d_hat``
            (n_envs, n_steps, 3) and ``flags`` (n_envs, n_steps); with ``"poses"``,
            ``q_true`` and ``q_meas``.
        """
        if record not in (False, True, "poses"):
            raise ValueError(f"record={record!r}; allowed: False, True, 'poses'")
        shape = (self.n_envs, n_steps, 3)
        poses = record == "poses"
        if record:
            keys = {"q_true", "q_meas"} if poses else {"q_true", "q_meas", "effort", "volts",
                                                      "flags", "d_hat"}
            old = (into if into is not None and set(into) == keys
                   and into["q_true"].shape == shape else None)
            for a in (old or {}).values():
                a.fill(0)

            def buf(name: str, dtype: type = float, shp: tuple[int, ...] = shape) -> np.ndarray:
                return old[name] if old is not None else np.zeros(shp, dtype)

            recs = [buf("q_true"), buf("q_meas")]
            if poses:
                recs += [self._empty3] * 2
                flags, dhat = self._empty2, self._empty3
            else:
                recs += [buf("effort"), buf("volts")]
                flags, dhat = buf("flags", np.int8, shape[:2]), buf("d_hat")
        else:  # reuse empty buffers: the env calls this once per agent step
            recs = [self._empty3] * 4
            flags = self._empty2
            dhat = self._empty3
        dist = self._empty3 if disturbance is None else disturbance
        for mod, idx in self.groups:
            # K.use_phased is closed_loop's own choice (its Python form: no dispatch cost
            # per env step); calling the chosen path directly compiles only the path used
            phased = K.use_phased.py_func(idx.shape[0], int(n_steps))
            kern = mod.closed_loop_phased if phased else mod.closed_loop_serial
            kern(idx, self.pp, self.st, self.cp, self.cs, ref_pos, ref_vel, ref_acc, ref_idx,
                 k0, int(n_steps), added, dist, metric_start, float(guard), self.acc,
                 recs[0], recs[1], recs[2], recs[3], flags, dhat)
        if not record:
            return None
        if poses:
            return {"q_true": recs[0], "q_meas": recs[1]}
        return {"q_true": recs[0], "q_meas": recs[1], "effort": recs[2], "volts": recs[3],
                "flags": flags, "d_hat": dhat}


@dataclass(frozen=True)
class ClosedLoopResult:
    """One closed-loop run of a reference (SI units; arrays (n_steps, 3)).

    Attributes
    ----------
    reference : Reference
    controller : str
    t : numpy.ndarray, shape (n_steps,)
        Time [s].
    q_true, q_meas : numpy.ndarray
        True and measured pose at ``t`` [m, rad].
    effort : numpy.ndarray
        Total effort over each sample (effort units).
    volts : numpy.ndarray
        Amplifier outputs per actuator [V].
    flags : numpy.ndarray of int8, shape (n_steps,)
        Bit 1 saturation, bit 2 probe out of range.
    d_hat : numpy.ndarray
        The law's disturbance estimate (zeros without one) [effort units].
    diverged : bool
        The true error left the guard and the run stopped early (the rest of
        the arrays is zero).
    metrics : TrackingMetrics
        docs/model.md §5 metrics over the reference proper.
    """

    reference: Reference
    controller: str
    t: np.ndarray
    q_true: np.ndarray
    q_meas: np.ndarray
    effort: np.ndarray
    volts: np.ndarray
    flags: np.ndarray
    d_hat: np.ndarray
    diverged: bool
    metrics: TrackingMetrics

    @property
    def error_measured(self) -> np.ndarray:
        """Measured-pose tracking error ``q_meas - ref`` (n_steps, 3) [m, rad]."""
        return self.q_meas - self.reference.pos

    @property
    def error_true(self) -> np.ndarray:
        """True-pose tracking error ``q_true - ref`` (n_steps, 3) [m, rad]."""
        return self.q_true - self.reference.pos


def _controllers_for(controller: Controller | Sequence[Controller], n: int) -> list[Controller]:
    if isinstance(controller, Controller):
        return [controller] * n
    ctrls = list(controller)
    if len(ctrls) != n:
        raise ValueError(f"got {len(ctrls)} controllers for a batch of {n}")
    for c in ctrls:
        if not isinstance(c, Controller):
            raise ValueError(f"controller {c!r} is not a ztt_env.loop.Controller")
    return ctrls


def _batch_len(x: object, single: type | None) -> int | None:
    """Length of a per-run batch argument, or None for one object shared by all runs.

    Any sized iterable is a batch (a list, a tuple, a ``range``, a 1-D numpy
    array); a ``single`` instance, a number or a 0-d array is not.
    """
    if x is None or (single is not None and isinstance(x, single)) or isinstance(x, str):
        return None
    if np.ndim(x) == 0 and not isinstance(x, Sequence):
        return None
    return len(x)  # type: ignore[arg-type]


def _check_reference(reference: Reference) -> None:
    if not isinstance(reference, Reference):
        hint = ""
        if isinstance(reference, np.ndarray) or isinstance(reference, (list, tuple)):
            hint = ("; an array of poses (n, 3) [m, rad, rad] becomes one with "
                    "ztt_env.references.from_array(pos, dt=...)")
        raise ValueError(f"reference must be a ztt_env.references.Reference, got "
                         f"{type(reference).__name__}{hint}")


def _metrics_from_acc(a: np.ndarray, n_window: int) -> TrackingMetrics | None:
    """Return the metrics of a whole run from its running accumulators, or None.

    The compiled loop sums the same squares in the same (sample) order as
    :func:`ztt_env.metrics.tracking_metrics` does over the recorded arrays, so
    the numbers are identical; ``None`` when the run diverged or a sum is not
    finite (then the recorded arrays decide).

    Parameters
    ----------
    a : numpy.ndarray, shape (N_ACC,)
        Accumulators of one run (``A_*`` columns of :mod:`ztt_env.loop.kernels`).
    n_window : int
        Samples from the metric start to the end of the reference.
    """
    if a[K.A_DIVERGED] != 0.0 or a[K.A_N] != n_window or n_window < 1:
        return None
    sums = a[K.A_SSE_MEAS:K.A_SSE_TRUE + 3], a[K.A_SSU:K.A_SSU + 3]
    if not (np.all(np.isfinite(sums[0])) and np.all(np.isfinite(sums[1]))):
        return None
    m = accumulated_metrics(a)
    return TrackingMetrics(**{k: m[k] for k in _SERIES_FIELDS},
                           saturation_count=int(m["saturation_count"]),
                           probe_out_count=int(m["probe_out_count"]),
                           n_samples=int(m["n_samples"]))


_SERIES_FIELDS = ("rmse_measured", "rmse_true", "max_error_measured", "max_error_true",
                  "effort_rms", "effort_max")


def simulate(reference: Reference, controller: Controller,
             params: StageParams | None = None, seed: int = 0,
             residual: np.ndarray | None = None,
             disturbance: np.ndarray | None = None,
             guard: float = DEFAULT_GUARD) -> ClosedLoopResult:
    """Run one reference in closed loop, recording every sample.

    Parameters
    ----------
    reference : Reference
        The trajectory to track (its ``dt`` must equal the plant's).
    controller : Controller
        A baseline (its gains are packed; its Python state is not touched).
    params : StageParams, optional
        Plant parameters (default ``StageParams()``).
    seed : int
        Sensor-noise seed.
    residual : numpy.ndarray, shape (n_steps, 3), optional
        Additive effort per sample (e.g. a learned correction); the controller
        knows it (its observer sees the total effort).
    disturbance : numpy.ndarray, shape (n_steps, 3), optional
        Effort added at the plant input that the controller does not know.
    guard : float
        Divergence guard on the true error [m or rad].

    Returns
    -------
    ClosedLoopResult
    """
    _check_reference(reference)
    params = StageParams() if params is None else params
    if (abs(reference.dt - params.dt) > DT_TOLERANCE
            or abs(controller.dt - params.dt) > DT_TOLERANCE):
        raise ValueError(f"reference dt={reference.dt!r}, controller dt={controller.dt!r} and "
                         f"plant dt={params.dt!r} must agree")
    n = reference.n_steps
    res = (np.zeros((1, 0, 3)) if residual is None
           else check_series("residual", residual, 1, n))
    dist = (None if disturbance is None
            else check_series("disturbance", disturbance, 1, n))
    batch = LoopBatch([params], [controller], resolve_seeds(seed, 1))
    pos, vel, acc = _ref_arrays(reference)
    zeros = np.zeros(1, dtype=np.int64)
    out = batch.run(pos, vel, acc, zeros, zeros, n, res,
                    np.array([reference.metric_start], dtype=np.int64), guard, record=True,
                    disturbance=dist)
    assert out is not None
    eff = out["effort"][0]
    m = _metrics_from_acc(batch.acc[0], n - reference.metric_start)
    if m is None:  # diverged (or not finite): the arrays' zero tail counts, as documented
        m = tracking_metrics(reference.pos, out["q_meas"][0], out["q_true"][0], eff,
                             out["flags"][0], reference.metric_start)
    return ClosedLoopResult(reference, controller.name, reference.t, out["q_true"][0],
                            out["q_meas"][0], eff, out["volts"][0], out["flags"][0],
                            out["d_hat"][0], bool(batch.acc[0, K.A_DIVERGED]), m)


@dataclass(frozen=True)
class BatchResult:
    """Running metrics of a batch of closed-loop runs (SI; arrays (n_runs, 3)).

    Attributes
    ----------
    rmse_measured, rmse_true, max_error_measured, max_error_true : numpy.ndarray
        Per run and axis [m, rad], over the reference proper.
    effort_rms, effort_max : numpy.ndarray
        Total effort statistics (effort units).
    saturation_count, probe_out_count : numpy.ndarray of int, shape (n_runs,)
    diverged : numpy.ndarray of bool, shape (n_runs,)
        The run left the guard; its metrics cover only the samples before.
    """

    rmse_measured: np.ndarray
    rmse_true: np.ndarray
    max_error_measured: np.ndarray
    max_error_true: np.ndarray
    effort_rms: np.ndarray
    effort_max: np.ndarray
    saturation_count: np.ndarray
    probe_out_count: np.ndarray
    diverged: np.ndarray


def simulate_batch(reference: Reference, controllers: Controller | Sequence[Controller],
                   params: StageParams | Sequence[StageParams] | None = None,
                   seeds: int | Sequence[int] | np.ndarray = 0, n_runs: int | None = None,
                   guard: float = DEFAULT_GUARD) -> BatchResult:
    """Run many (controller gains × plant parameters × seeds) on one reference at once.

    Nothing is recorded per sample; metrics are accumulated in the compiled
    loop, so a batch of hundreds of long runs fits in memory.

    Parameters
    ----------
    reference : Reference
    controllers : Controller or sequence of Controller
        One for all runs or one per run.
    params : StageParams or sequence of StageParams, optional
        One for all runs or one per run (default ``StageParams()``).
    seeds : int, or sequence or 1-D array of int
        A sequence (a list, ``range`` or ``numpy.arange(64)``) gives run ``i``
        the noise of ``simulate(..., seed=seeds[i])``; one int gives every run
        the noise of ``simulate(..., seed=seeds)``.
    n_runs : int, optional
        Batch size when every argument is a single object.
    guard : float
        Divergence guard [m or rad].

    Returns
    -------
    BatchResult
    """
    _check_reference(reference)
    sizes = {name: size for name, size in (("controllers", _batch_len(controllers, Controller)),
                                           ("params", _batch_len(params, StageParams)),
                                           ("seeds", _batch_len(seeds, None)))
             if size is not None}
    n = n_runs if n_runs is not None else max(sizes.values(), default=1)
    if any(s != n for s in sizes.values()):
        raise ValueError(f"batch arguments have lengths {sizes}; they must all be {n}")
    ctrls = _controllers_for(controllers, n)
    plist = ([StageParams() if params is None else params] * n
             if params is None or isinstance(params, StageParams) else list(params))
    seed_states = (resolve_seeds(np.asarray(seeds), n) if "seeds" in sizes
                   else np.array([resolve_seeds(seeds, 1)[0]] * n, dtype=np.uint64))
    batch = LoopBatch(plist, ctrls, seed_states)
    pos, vel, acc = _ref_arrays(reference)
    zeros = np.zeros(n, dtype=np.int64)
    batch.run(pos, vel, acc, zeros, zeros, reference.n_steps, np.zeros((n, 0, 3)),
              np.full(n, reference.metric_start, dtype=np.int64), guard)
    m = accumulated_metrics(batch.acc)
    return BatchResult(**{f.name: m[f.name] for f in fields(BatchResult)})
