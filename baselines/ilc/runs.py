"""ILC's closed-loop runs: a feed-forward on its paths, one run or a compiled batch, in chunks."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines import LoopBatch, simulate
from baselines.ilc.signals import offset_reference
from ztt_env import StageParams
from ztt_env.loop.accumulators import accumulated_metrics
from ztt_env.loop.closed_loop import DEFAULT_GUARD
from ztt_env.loop.controller import Controller
from ztt_env.plant.api import resolve_seeds
from ztt_env.references import Reference


def split_paths(x: np.ndarray, paths: tuple[str, ...]
                ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Return the reference offset and the effort of inputs ``x`` (n, n_in); None if absent."""
    off = eff = None
    for k, p in enumerate(paths):
        block = np.ascontiguousarray(x[:, 3 * k:3 * k + 3])
        if p == "reference":
            off = block
        else:
            eff = block
    return off, eff


def run_once(reference: Reference, x: np.ndarray, paths: tuple[str, ...],
             controller: Controller, params: StageParams, seed: int) -> Any:
    """Run ``reference`` once with the feed-forward ``x`` on its ``paths`` (every sample)."""
    off, eff = split_paths(x, paths)
    ref = reference if off is None else offset_reference(reference, off)
    return simulate(ref, controller, params, seed=seed, residual=eff)


def rmse_of(err: np.ndarray, start: int) -> np.ndarray:
    """Return the RMSE per axis of ``err`` (n, 3) from sample ``start`` on."""
    return np.sqrt(np.mean(err[start:] ** 2, axis=0))


#: An ILC's inputs on samples ``lo:hi`` of a batch of runs: ``get(lo, hi)`` returns
#: (n_runs, hi - lo, n_in), path by path (see :func:`run_batch`).
Inputs = Callable[[int, int], np.ndarray]


#: Samples x axes of each array recorded per chunk of a batch (about 100 MB).
_CHUNK_VALUES = 1 << 22


@dataclass(frozen=True)
class Runs:
    """Metrics of a batch of runs against the reference ``r`` itself (not ``r + f``), SI."""

    rmse_measured: np.ndarray     # (n_runs, 3)
    rmse_true: np.ndarray         # (n_runs, 3)
    saturation_count: np.ndarray  # (n_runs,)
    probe_out_count: np.ndarray   # (n_runs,)
    diverged: np.ndarray          # (n_runs,)
    error: np.ndarray | None      # (n_runs, n_steps, 3): r - y_meas, when asked for


def _chunk_inputs(get: Inputs, n: int, a: int, b: int, paths: tuple[str, ...],
                  dt: float) -> tuple[np.ndarray | None, ...]:
    """Offset, its velocity and acceleration, and effort on samples ``a:b``.

    The offset's derivatives are the central differences of
    :func:`offset_reference` (zero outside ``[0, n)``), so a chunked batch runs
    exactly what :func:`run_once` runs.
    """
    lo, hi = max(a - 1, 0), min(b + 1, n)
    x = get(lo, hi)
    off = vel = acc = eff = None
    for k, p in enumerate(paths):
        cols = slice(3 * k, 3 * k + 3)
        if p == "effort":
            eff = np.ascontiguousarray(x[:, a - lo:a - lo + b - a, cols])
            continue
        f = np.zeros((x.shape[0], b - a + 2, 3))
        f[:, lo - a + 1:hi - a + 1] = x[:, :, cols]
        off = f[:, 1:-1]
        vel = (f[:, 2:] - f[:, :-2]) / (2.0 * dt)
        acc = (f[:, 2:] - 2.0 * off + f[:, :-2]) / (dt * dt)
    return off, vel, acc, eff


def _sum_squares(x: np.ndarray) -> np.ndarray:
    """Return the sum over samples of ``x ** 2``, (n_runs, n, 3) -> (n_runs, 3).

    As dot products along the samples (a tenth of the time of ``(x ** 2).sum(axis=1)``).
    """
    xt = x.transpose(0, 2, 1)
    if hasattr(np, "vecdot"):  # NumPy >= 2
        return np.vecdot(xt, xt)
    return np.einsum("rkn,rkn->rk", xt, xt)


def run_batch(reference: Reference, controller: Controller, plants: Sequence[StageParams],
               seeds: Sequence[int] | np.ndarray, inputs: Inputs | None,
               paths: tuple[str, ...], *, errors: bool = False) -> Runs:
    """Run ``len(plants)`` runs of ``reference`` in one compiled batch, chunked in time.

    Run ``i`` is what ``run_once(reference, x_i, paths, controller, plants[i], seeds[i])``
    runs (the compiled loop and noise stream of :func:`baselines.simulate`), with
    ``x_i`` its rows of ``inputs``; the RMSEs are against ``reference`` itself, as
    :func:`learn_ilc` measures a trial. Pass the same plant object for runs
    that share a plant: it is packed once.

    Parameters
    ----------
    inputs : callable or None
        ``inputs(lo, hi)``: the ILC's inputs of samples ``lo:hi``, shape
        (n_runs, hi - lo, n_in); None: the base alone.
    errors : bool
        Also return every run's measured error ``r − y_meas`` (n_runs, n_steps, 3) [m, rad].
    """
    n_runs, n, ms, dt = len(plants), reference.n_steps, reference.metric_start, reference.dt
    batch = LoopBatch(list(plants), [controller] * n_runs,
                      resolve_seeds(np.asarray(seeds, dtype=np.int64), n_runs))
    chunk = max(1024, min(n, _CHUNK_VALUES // n_runs))
    zeros = np.zeros(n_runs, dtype=np.int64)
    per_run = np.arange(n_runs, dtype=np.int64)
    sse_m, sse_t = np.zeros((n_runs, 3)), np.zeros((n_runs, 3))
    err = np.empty((n_runs, n, 3)) if errors else None
    no_res = np.zeros((n_runs, 0, 3))
    last = None  # the record of the last chunk, written over by the next
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        r = reference.pos[a:b]
        off = vel = acc = eff = None
        if inputs is not None:
            off, vel, acc, eff = _chunk_inputs(inputs, n, a, b, paths, dt)
        if off is None or vel is None or acc is None:
            pos, rv, ra, idx = (r[None], reference.vel[a:b][None], reference.acc[a:b][None],
                                zeros)
        else:
            pos, rv, ra, idx = (r[None] + off, reference.vel[a:b][None] + vel,
                                reference.acc[a:b][None] + acc, per_run)
        out = batch.run(np.ascontiguousarray(pos), np.ascontiguousarray(rv),
                        np.ascontiguousarray(ra), idx, zeros, b - a,
                        no_res if eff is None else eff, np.full(n_runs, ms - a, dtype=np.int64),
                        DEFAULT_GUARD, record="poses", into=last)
        if out is None:
            raise RuntimeError("the compiled loop returned no recorded arrays")
        em, et = out["q_meas"], out["q_true"]
        np.subtract(r[None], em, out=em)  # the errors, in the recorded arrays' place
        np.subtract(r[None], et, out=et)
        w = max(ms - a, 0)
        sse_m += _sum_squares(em[:, w:])
        sse_t += _sum_squares(et[:, w:])
        if err is not None:
            err[:, a:b] = em
        last = out
        del em, et
    m = accumulated_metrics(batch.acc)
    n_win = max(n - ms, 1)
    return Runs(np.sqrt(sse_m / n_win), np.sqrt(sse_t / n_win),
                 np.asarray(m["saturation_count"], dtype=np.int64).reshape(n_runs),
                 np.asarray(m["probe_out_count"], dtype=np.int64).reshape(n_runs),
                 np.asarray(m["diverged"], dtype=bool).reshape(n_runs), err)


def rows_of(x: np.ndarray, rows: np.ndarray) -> Inputs:
    """Return the inputs ``x[rows[i]]`` of run ``i`` chunk by chunk (``x``: plant, sample, in)."""
    return lambda lo, hi: x[rows, lo:hi]

