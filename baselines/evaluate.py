"""Batched evaluation of many gain sets × references × plants in one compiled call.

The tuner's inner loop: every member of the batch is one (gain set, reference,
plant, noise seed) run, all advanced together by the closed-loop kernel of
:mod:`ztt_env.loop.loop_kernels` (references of one length share a call; plant ``i``
follows reference ``ref_idx[i]``). Nothing is recorded per sample unless the
chattering is asked for, which records the effort chunk by chunk.

The score (docs/model.md §7): a run's true-pose RMSE per axis divided by that
of SMC-NDO with the paper's gains on the *same* run (same reference, plant and
noise seed), averaged over the axes; 1.0 is the paper's SMC-NDO, lower is
better. Because the noise seeds are shared, the paper's gains score exactly
1.0 against themselves (the runs are bit-identical).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from baselines.smc_ndo import SMCNDO, SMCNDOGains
from ztt_env.loop import kernels as K
from ztt_env.loop.accumulators import accumulated_metrics
from ztt_env.loop.closed_loop import DEFAULT_GUARD, LoopBatch
from ztt_env.loop.controller import Controller
from ztt_env.params import DT_TOLERANCE, StageParams
from ztt_env.plant.api import resolve_seeds
from ztt_env.references import Reference
from ztt_env.score import check_reference_runs, run_ratios

__all__ = ["Evaluation", "Evaluator", "evaluate", "paper_baseline", "relative_scores", "aggregate",
           "CHUNK_MEMBER_STEPS"]

#: With chattering, members × samples recorded per compiled call (bounds the memory:
#: six float arrays of this many 3-vectors, about 150 MB at this value).
CHUNK_MEMBER_STEPS = 1_000_000


@dataclass(frozen=True)
class Evaluation:
    """Metrics of a grid of runs (gain set × reference × plant), SI units.

    Attributes
    ----------
    rmse_true, rmse_measured : numpy.ndarray, shape (n_gains, n_refs, n_plants, 3)
        True- and measured-pose RMSE over each reference proper [m, rad]; ``inf``
        for a run that diverged (as are its effort and chattering).
    effort_rms : numpy.ndarray, shape (n_gains, n_refs, n_plants, 3)
        RMS of the total effort (effort units).
    chattering : numpy.ndarray or None, shape (n_gains, n_refs, n_plants, 3)
        RMS of the effort's sample-to-sample change (effort units), when asked.
    saturation_count, probe_out_count : numpy.ndarray of int64, shape (n_gains, n_refs, n_plants)
        Samples with an amplifier clipped / a probe out of its range.
    diverged : numpy.ndarray of bool, shape (n_gains, n_refs, n_plants)
        The true error left the guard (the run stopped there).
    """

    rmse_true: np.ndarray
    rmse_measured: np.ndarray
    effort_rms: np.ndarray
    chattering: np.ndarray | None
    saturation_count: np.ndarray
    probe_out_count: np.ndarray
    diverged: np.ndarray

    @property
    def n_gains(self) -> int:
        """Number of gain sets."""
        return int(self.rmse_true.shape[0])

    @property
    def feasible(self) -> np.ndarray:
        """Per gain set: no run diverged, saturated or left the probe range, shape (n_gains,)."""
        bad = self.diverged | (self.saturation_count > 0) | (self.probe_out_count > 0)
        return ~bad.reshape(self.n_gains, -1).any(axis=1)

    def infeasible_reason(self, g: int) -> str | None:
        """Return why gain set ``g`` is infeasible (counts of bad runs), or None if it is not."""
        parts = []
        for label, bad in (("diverged", self.diverged[g]),
                           ("saturated", self.saturation_count[g] > 0),
                           ("probe out of range", self.probe_out_count[g] > 0)):
            n = int(np.count_nonzero(bad))
            if n:
                parts.append(f"{label} on {n}/{bad.size} runs")
        return "; ".join(parts) if parts else None

    def constraints(self, g: int) -> list[float]:
        """Optuna constraint values of gain set ``g`` (feasible iff all <= 0).

        ``[diverged runs, saturated samples, probe-out samples]`` summed over
        the grid.
        """
        return [float(np.count_nonzero(self.diverged[g])),
                float(self.saturation_count[g].sum()), float(self.probe_out_count[g].sum())]


def _check_inputs(controllers: Sequence[Controller], references: Sequence[Reference],
                  plants: Sequence[StageParams]) -> None:
    if not controllers:
        raise ValueError("no gain sets to evaluate")
    if not references:
        raise ValueError("no references to evaluate on")
    if not plants:
        raise ValueError("no plants to evaluate on")
    for r in references:
        if not isinstance(r, Reference):
            raise ValueError(f"reference {r!r} is not a ztt_env.references.Reference")
    for c in controllers:
        if not isinstance(c, Controller):
            raise ValueError(f"controller {c!r} is not a baselines Controller")
    dts = {float(r.dt) for r in references} | {float(p.dt) for p in plants} | {
        float(c.dt) for c in controllers}
    if max(dts) - min(dts) > DT_TOLERANCE:
        raise ValueError(f"references, plants and controllers must share one dt; got "
                         f"{sorted(dts)}")


def _noise_seeds(seeds: int | Sequence[int] | np.ndarray | None, n_refs: int,
                 n_plants: int) -> np.ndarray:
    """Per (reference, plant) sensor-noise seeds, shape (n_refs, n_plants)."""
    if seeds is None:
        return np.arange(n_refs * n_plants, dtype=np.int64).reshape(n_refs, n_plants)
    arr = np.asarray(seeds, dtype=np.int64)
    if arr.ndim == 0:
        return np.full((n_refs, n_plants), int(arr), dtype=np.int64)
    if arr.shape == (n_plants,):
        return np.broadcast_to(arr, (n_refs, n_plants)).copy()
    if arr.shape == (n_refs, n_plants):
        return arr.copy()
    raise ValueError(f"seeds have shape {arr.shape}; expected (), ({n_plants},) or "
                     f"({n_refs}, {n_plants})")


class Evaluator:
    """Evaluate gain sets on fixed references × plants × seeds, reusing the batches.

    Packing a plant (its exact zero-order-hold matrices) costs tens of ms, far
    more than the controller; the evaluator packs each batch layout once and,
    on later calls with as many gain sets, only swaps the packed controllers
    and resets the state (:meth:`baselines.LoopBatch.reset_all`), so each call
    runs exactly as a fresh :func:`evaluate` would.

    Parameters are those of :func:`evaluate` without the controllers.
    """

    def __init__(self, references: Sequence[Reference], plants: Sequence[StageParams],
                 seeds: int | Sequence[int] | np.ndarray | None = None, *,
                 chattering: bool = False, guard: float = DEFAULT_GUARD) -> None:
        self.references = list(references)
        self.plants = list(plants)
        if not self.references:
            raise ValueError("no references to evaluate on")
        if not self.plants:
            raise ValueError("no plants to evaluate on")
        self.noise = _noise_seeds(seeds, len(self.references), len(self.plants))
        self.chattering = bool(chattering)
        self.guard = float(guard)
        self._groups: dict[int, list[int]] = {}
        for i, r in enumerate(self.references):
            self._groups.setdefault(r.n_steps, []).append(i)
        self._refs = {n: tuple(np.ascontiguousarray(np.stack([getattr(self.references[i], k)
                                                              for i in idx]))
                               for k in ("pos", "vel", "acc"))
                      for n, idx in self._groups.items()}
        self._batches: dict[tuple[int, int], LoopBatch] = {}

    def __call__(self, controllers: Sequence[Controller]) -> Evaluation:
        """Run every controller on every reference and plant; see :func:`evaluate`."""
        ctrls = list(controllers)
        refs, plist = self.references, self.plants
        _check_inputs(ctrls, refs, plist)
        ng, nr, npl = len(ctrls), len(refs), len(plist)
        shape = (ng, nr, npl)
        out = {k: np.zeros(shape + (3,)) for k in ("rmse_true", "rmse_measured", "effort_rms")}
        chat = np.zeros(shape + (3,)) if self.chattering else None
        sat = np.zeros(shape, dtype=np.int64)
        probe = np.zeros(shape, dtype=np.int64)
        div = np.zeros(shape, dtype=bool)
        for n_steps, idx in self._groups.items():
            # members ordered (gain, reference of the group, plant)
            g_of, r_of, p_of = (a.ravel() for a in np.meshgrid(
                np.arange(ng), np.asarray(idx), np.arange(npl), indexing="ij"))
            local = {ri: k for k, ri in enumerate(idx)}
            seed_states = resolve_seeds(self.noise[r_of, p_of].tolist(), len(g_of))
            members = [ctrls[g] for g in g_of]
            batch = self._batches.get((n_steps, ng))
            if batch is None:
                batch = LoopBatch([plist[p] for p in p_of], members, seed_states)
                self._batches[(n_steps, ng)] = batch
            else:
                batch.set_controllers(members)
                batch.reset_all(seed_states)
            pos, vel, acc = self._refs[n_steps]
            ref_idx = np.array([local[r] for r in r_of], dtype=np.int64)
            mstart = np.array([refs[r].metric_start for r in r_of], dtype=np.int64)
            sq_du = _run(batch, pos, vel, acc, ref_idx, mstart, n_steps, self.guard,
                         self.chattering)
            m = accumulated_metrics(batch.acc)
            sel = (g_of, r_of, p_of)
            for k in out:
                out[k][sel] = m[k]
            sat[sel] = m["saturation_count"]
            probe[sel] = m["probe_out_count"]
            div[sel] = m["diverged"]
            if chat is not None and sq_du is not None:
                n_diff = np.maximum(m["n_samples"] - 1, 1)[:, None]
                chat[sel] = np.sqrt(sq_du / n_diff)
        _diverged_to_inf(div, out["rmse_true"], out["rmse_measured"], out["effort_rms"], chat)
        return Evaluation(out["rmse_true"], out["rmse_measured"], out["effort_rms"], chat,
                          sat, probe, div)


def _diverged_to_inf(diverged: np.ndarray, *metrics: np.ndarray | None) -> None:
    """Set the per-axis metrics of diverged runs to ``inf``, in place (the one rule).

    A diverged run stopped early: its partial sums are no RMSE of the reference.

    Parameters
    ----------
    diverged : numpy.ndarray of bool, shape (n_gains, n_refs, n_plants)
    *metrics : numpy.ndarray, shape (n_gains, n_refs, n_plants, 3), or None (skipped)
    """
    for arr in metrics:
        if arr is not None:
            arr[diverged] = np.inf


def evaluate(controllers: Sequence[Controller], references: Sequence[Reference],
             plants: Sequence[StageParams], seeds: int | Sequence[int] | np.ndarray | None = None,
             *, chattering: bool = False, guard: float = DEFAULT_GUARD) -> Evaluation:
    """Run every controller on every reference and plant, batched.

    References of equal length run in one compiled call (all gain sets and
    plants together); references of other lengths run in one call per length.

    Parameters
    ----------
    controllers : sequence of Controller, length n_gains
        The gain sets (as built controllers, e.g. by
        :func:`baselines.make_controller`).
    references : sequence of Reference, length n_refs
    plants : sequence of StageParams, length n_plants
        Plant parameters (repeat one object with different ``seeds`` for
        several noise realisations of one plant).
    seeds : int, array_like of shape (n_plants,) or (n_refs, n_plants), optional
        Sensor-noise seed of each (reference, plant) run, shared by every gain
        set (common random numbers); default ``ref_index * n_plants + plant_index``.
    chattering : bool
        Also compute the RMS of the effort's sample-to-sample change (records
        the effort in chunks; slower).
    guard : float
        Divergence guard on the true error [m or rad].

    Returns
    -------
    Evaluation
    """
    return Evaluator(references, plants, seeds, chattering=chattering, guard=guard)(controllers)


def _run(batch: LoopBatch, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray,
         ref_idx: np.ndarray, mstart: np.ndarray, n_steps: int, guard: float,
         chattering: bool) -> np.ndarray | None:
    """Advance ``batch`` over the whole reference; return Σ(Δu)² per member if asked."""
    n = batch.n_envs
    no_residual = np.zeros((n, 0, 3))
    if not chattering:
        batch.run(pos, vel, acc, ref_idx, np.zeros(n, dtype=np.int64), n_steps, no_residual,
                  mstart, guard)
        return None
    chunk = max(K.PHASED_MAX_STEPS, CHUNK_MEMBER_STEPS // n)
    sq = np.zeros((n, 3))
    prev = np.zeros((n, 3))
    for start in range(0, n_steps, chunk):
        steps = min(chunk, n_steps - start)
        rec = batch.run(pos, vel, acc, ref_idx, np.full(n, start, dtype=np.int64), steps,
                        no_residual, mstart, guard, record=True)
        if rec is None:
            raise RuntimeError("LoopBatch.run(record=True) returned no record")
        u = rec["effort"]
        k = start + np.arange(steps)
        # differences u_k - u_{k-1} with both samples in the metric window
        full = np.concatenate([prev[:, None, :], u], axis=1)
        du = np.diff(full, axis=1)
        inside = (k[None, :] > mstart[:, None])[:, :, None]
        sq += np.sum(np.where(inside, du * du, 0.0), axis=1)
        prev = u[:, -1, :]
    return sq


def paper_baseline(references: Sequence[Reference], plants: Sequence[StageParams],
                   seeds: int | Sequence[int] | np.ndarray | None = None, *,
                   chattering: bool = False, dt: float | None = None) -> Evaluation:
    """Evaluate SMC-NDO with the paper's Table 2 gains (the score's denominator).

    Parameters are those of :func:`evaluate`; ``dt`` defaults to the first
    plant's.

    Returns
    -------
    Evaluation
        With ``n_gains == 1``.
    """
    step = float(plants[0].dt) if dt is None else float(dt)
    return evaluate([SMCNDO(SMCNDOGains.paper(), step)], references, plants, seeds,
                    chattering=chattering)


def relative_scores(result: Evaluation, baseline: Evaluation) -> np.ndarray:
    """Per-run §7 score: true-pose RMSE over the baseline's, averaged over axes.

    The ratio is :func:`ztt_env.score.run_ratios`; the mean of these over
    references and plants (:func:`aggregate`) is :func:`ztt_env.score.score`.

    Parameters
    ----------
    result : Evaluation
        Shape (n_gains, n_refs, n_plants, 3) metrics.
    baseline : Evaluation
        The paper's SMC-NDO on the same references, plants and seeds
        (n_gains 1).

    Returns
    -------
    numpy.ndarray, shape (n_gains, n_refs, n_plants)

    Raises
    ------
    ValueError
        If the grids differ or the baseline diverged or has a zero RMSE.
    """
    if baseline.rmse_true.shape[1:] != result.rmse_true.shape[1:]:
        raise ValueError(f"baseline grid {baseline.rmse_true.shape[1:]} differs from "
                         f"{result.rmse_true.shape[1:]}")
    base = baseline.rmse_true[0]
    check_reference_runs(base, baseline.diverged)
    return np.mean(run_ratios(result.rmse_true, base[None]), axis=-1)


def aggregate(per_plant: np.ndarray, cvar_alpha: float | None = None) -> np.ndarray:
    """Aggregate per-plant scores: the mean, or the CVaR (mean of the worst tail).

    Parameters
    ----------
    per_plant : numpy.ndarray, shape (n_gains, n_plants)
        Score of each gain set on each plant (averaged over references).
    cvar_alpha : float, optional
        Tail fraction in (0, 1]: the mean over the ``ceil(alpha n_plants)``
        worst plants (1 is the mean). ``None``: the mean.

    Returns
    -------
    numpy.ndarray, shape (n_gains,)
    """
    if cvar_alpha is None:
        return per_plant.mean(axis=1)
    if not 0.0 < float(cvar_alpha) <= 1.0:
        raise ValueError(f"cvar_alpha={cvar_alpha!r} must be in (0, 1]")
    n = per_plant.shape[1]
    k = max(1, int(np.ceil(float(cvar_alpha) * n - 1e-9)))
    worst = np.sort(per_plant, axis=1)[:, n - k:]
    return worst.mean(axis=1)
