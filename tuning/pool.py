"""Helper processes that run shares of the plants of an objective's stages.

The compiled closed loop holds the GIL and runs on one core, and one study
worker waits for each batch's scores before its sampler asks the next batch.
:class:`PlantPool` lets :class:`tuning.objective.Objective` run a stage's
curves on a share of its plants in each of ``n - 1`` helper processes while
the calling process runs the first share: every run is independent of the
others, so the assembled arrays are those of one process, bit for bit, and the
study asks the same trials (``--eval-processes``).
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import weakref
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from baselines import make_controller
from baselines.evaluate import Evaluator

__all__ = ["PlantPool", "plant_shares"]


def plant_shares(plants: np.ndarray, n: int) -> list[np.ndarray]:
    """Split a stage's plant indices into ``n`` consecutive shares (some may be empty)."""
    return list(np.array_split(np.asarray(plants), n))


def _stage_arrays(ev: Any) -> tuple[np.ndarray, ...]:
    return (ev.rmse_true, ev.rmse_measured, ev.effort_rms, ev.saturation_count,
            ev.probe_out_count, ev.diverged)


def _serve(conn: Any, space: Any, refset: Any, stages: list[tuple[np.ndarray, np.ndarray]],
           n: int, share: int) -> None:
    """Body of a helper: evaluate share ``share`` of each requested stage until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    evaluators: dict[int, Any] = {}
    dt = refset.plants[0].dt
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        k, params = msg
        try:
            if k not in evaluators:
                curves, plants = stages[k]
                mine = plant_shares(plants, n)[share]
                evaluators[k] = Evaluator([refset.references[i] for i in curves],
                                          [refset.plants[j] for j in mine],
                                          refset.noise_seeds[np.ix_(curves, mine)])
            ctrls = [make_controller(space.controller, space.gains_from_params(p), dt=dt)
                     for p in params]
            conn.send(("ok", _stage_arrays(evaluators[k](ctrls))))
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


def _stop(procs: list[Any], conns: list[Any]) -> None:
    for c in conns:
        try:
            c.send(None)
            c.close()
        except (OSError, ValueError, BrokenPipeError):
            pass
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.terminate()


class PlantPool:
    """``n - 1`` helper processes, each holding the objective's set, for shares ``1..n-1``.

    Parameters
    ----------
    space : SearchSpace
    refset : ReferenceSet
    stages : list of (curves, plants)
        The objective's stages (:meth:`tuning.objective.Objective.stages`).
    n : int
        Shares of each stage's plants, >= 2 (the caller runs share 0).
    """

    def __init__(self, space: Any, refset: Any, stages: list[tuple[np.ndarray, np.ndarray]],
                 n: int) -> None:
        ctx = mp.get_context("spawn")
        self.n = int(n)
        self._conns: list[Any] = []
        self._procs: list[Any] = []
        for share in range(1, self.n):
            here, there = ctx.Pipe()
            p = ctx.Process(target=_serve, args=(there, space, refset, stages, self.n, share),
                            daemon=True)
            p.start()
            there.close()
            self._conns.append(here)
            self._procs.append(p)
        self._finalizer = weakref.finalize(self, _stop, self._procs, self._conns)

    def submit(self, k: int, params: Sequence[Mapping[str, float]]) -> None:
        """Ask every helper to run its share of stage ``k`` for ``params``."""
        for c in self._conns:
            c.send((k, [dict(p) for p in params]))

    def results(self) -> list[tuple[np.ndarray, ...]]:
        """Return the helpers' arrays of the last :meth:`submit`, shares ``1..n-1`` in order.

        Raises
        ------
        RuntimeError
            If a helper failed or is gone.
        """
        out = []
        for share, c in enumerate(self._conns, 1):
            try:
                status, value = c.recv()
            except (EOFError, OSError) as exc:
                raise RuntimeError(f"evaluation process {share} is gone ({exc!r})") from None
            if status != "ok":
                raise RuntimeError(f"evaluation process {share}: {value}")
            out.append(value)
        return out

    def close(self) -> None:
        """Stop the helpers."""
        self._finalizer()
