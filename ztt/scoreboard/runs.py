"""Running a scoreboard: every entry on every case, controllers batched, ILC beside them."""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from baselines import Controller, make_controller
from baselines.evaluate import evaluate
from ztt.scoreboard.config import Case, Layout, ScoreboardConfig, prepare
from ztt.scoreboard.entries import Entry, RunMetrics, Runner
from ztt.scoreboard.estimates import (
    LEARNED_KINDS,
    LEARNED_WORKERS,
    estimate_of,
    learning_plants,
    parallel,
    plan_of,
    work_units,
)
from ztt.scoreboard.scoring import NOISE_FLOOR_RATIO, cell_record, score_records
from ztt_env import StageParams, __version__
from ztt_env.console import Progress, log_stderr
from ztt_env.metrics import DISPLAY_UNITS
from ztt_env.protocol import TEST_PLANT_NOISE_SEED
from ztt_env.references import Reference


def _run_entry(runner: Runner, references: list[Reference], plants: list[StageParams],
               seeds: list[int], progress: Callable[[float], None] | None = None
               ) -> tuple[RunMetrics, float]:
    """Run every plant and seed of ``references`` through ``runner``; metrics and seconds.

    ``progress`` (the fraction done) goes to a runner that reports it
    (``runner.reports_progress``: an agent's, stepped in Python).
    """
    t0 = time.perf_counter()
    n, k = len(plants), len(references)
    refs = [r for r in references for _ in range(n)]
    kw = {"progress": progress} if progress and getattr(runner, "reports_progress", False) else {}
    res = RunMetrics.of(runner(refs, plants * k, seeds * k, **kw), n * k)
    return res, time.perf_counter() - t0


def _start_remote(cfg: ScoreboardConfig, work: list[tuple[str, Any, float]],
                  cases: list[Case], lay: Layout
                  ) -> tuple[ProcessPoolExecutor | None, dict[tuple[str, tuple[int, ...]], Any]]:
    """Start the ILC and twin entries' work in processes of their own, beside the rest.

    (See ``ilc_process``: both learn feed-forwards, and the rest is batched.)

    Returns the pool (None when nothing runs there) and a future per ``(entry, cases)``
    whose result is that of :func:`_run_entry`.
    """
    ilc = {e.name: e for e in cfg.entries if e.kind in LEARNED_KINDS}
    mine = [(k, key) for k, key, _ in work if k in ilc]
    others = [k for k, _, _ in work if k not in ilc]
    if not (parallel(cfg) and mine and others):
        return None, {}
    # spawn, not fork: the parent may hold threads (the progress bar) and numba's state
    pool = ProcessPoolExecutor(max_workers=min(LEARNED_WORKERS, len(mine)),
                               mp_context=multiprocessing.get_context("spawn"))
    futs = {(k, tuple(key)): pool.submit(_run_entry, ilc[k].runner,
                                         [cases[i].reference for i in key], lay.plants,
                                         lay.seeds) for k, key in mine}
    return pool, futs


@dataclass
class _Controllers:
    """The gain sets of a run, evaluated in one call per case."""

    #: The entries without a runner (baselines, tuned gains), first in :attr:`controllers`.
    entries: list[Entry]
    #: Their controllers, then the paper's SMC-NDO if no entry is, then hidden ILC bases.
    controllers: list[Controller]
    #: Index of the paper's SMC-NDO (the ratios' denominator) in :attr:`controllers`.
    denominator: int
    #: Per ILC entry: the index of its base controller and the base's label.
    ilc_base: dict[str, tuple[int, str]]


def _controllers(cfg: ScoreboardConfig, dt: float) -> _Controllers:
    """Return the gain sets of ``cfg``: its controller entries, the denominator, ILC bases."""
    ctrl_entries = [e for e in cfg.entries if e.runner is None]
    denom_i = next((i for i, e in enumerate(ctrl_entries) if e.is_paper_smc_ndo), None)
    ctrls = [e.make_controller(dt) for e in ctrl_entries]
    if denom_i is None:  # the denominator runs even when its row is not asked for
        denom_i = len(ctrls)
        ctrls.append(make_controller("smc_ndo", dt=dt))
    # the base of each ILC entry runs in the same call (for its ratio to the base): the
    # entry with that gain set if there is one, else a row of its own that is not shown
    ilc_base: dict[str, tuple[int, str]] = {}
    for e in cfg.entries:
        if e.kind != "ilc":
            continue
        g = next((i for i, x in enumerate(ctrl_entries) if x.controller == e.controller
                  and (dict(x.gains) if x.gains else None) == (dict(e.gains) if e.gains
                                                                else None)), None)
        if g is None and e.controller == "smc_ndo" and not e.gains:
            g = denom_i
        if g is None:
            g = len(ctrls)
            ctrls.append(e.make_controller(dt))
        label = (ctrl_entries[g].name if g < len(ctrl_entries) else "smc_ndo" if g == denom_i
                 else f"{e.controller} ({(e.gains_file or 'given') if e.gains else 'paper'} "
                 "gains)")
        ilc_base[e.name] = (g, label)
    return _Controllers(ctrl_entries, ctrls, denom_i, ilc_base)


@dataclass
class _Results:
    """What the units of work of a run gave."""

    #: Per (controller index, case): the controller's metrics.
    by_ctrl: dict[tuple[int, int], RunMetrics] = field(default_factory=dict)
    #: Per case: the paper's SMC-NDO's metrics.
    denoms: dict[int, RunMetrics] = field(default_factory=dict)
    #: Per (entry name, case): the entry's metrics.
    results: dict[tuple[str, int], RunMetrics] = field(default_factory=dict)
    #: Seconds per part (``controllers_s``, ``<entry>_s``).
    timings: dict[str, float] = field(default_factory=lambda: {"controllers_s": 0.0})
    #: Per ILC entry, seconds per speed.
    by_speed: dict[str, dict[str, float]] = field(default_factory=dict)
    #: Every unit ran (False: interrupted).
    complete: bool = True


def _run_controllers(ctl: _Controllers, case: Case, key: int, lay: Layout,
                     out: _Results) -> None:
    """Evaluate every gain set on one case, in one call; store the metrics in ``out``."""
    t0 = time.perf_counter()
    ev = evaluate(ctl.controllers, [case.reference], lay.plants, np.asarray(lay.seeds))
    shown = ctl.entries + [None] * (len(ctl.controllers) - len(ctl.entries))
    for g, e in enumerate(shown):
        m = RunMetrics(ev.rmse_true[g, 0], ev.rmse_measured[g, 0],
                       ev.saturation_count[g, 0], ev.probe_out_count[g, 0], ev.diverged[g, 0])
        if g == ctl.denominator:
            out.denoms[key] = m
        out.by_ctrl[(g, key)] = m
        if e is not None:
            out.results[(e.name, key)] = m
    out.timings["controllers_s"] += time.perf_counter() - t0


def _run_runner(e: Entry, key: list[int], cases: list[Case], lay: Layout, fut: Any,
                out: _Results, progress: Callable[[float], None] | None = None) -> None:
    """Run (or collect from a learned entries' process, ``fut``) an entry on the cases ``key``."""
    n = len(lay.plants)
    if fut is not None:  # ran in a process of its own: its own time
        res, dt_s = fut.result()
    else:
        res, dt_s = _run_entry(e.runner, [cases[i].reference for i in key], lay.plants,
                               lay.seeds, progress)
    for j, i in enumerate(key):
        out.results[(e.name, i)] = res.take(slice(j * n, (j + 1) * n))
    out.timings[f"{e.name}_s"] = out.timings.get(f"{e.name}_s", 0.0) + dt_s
    if e.kind == "ilc":
        sp = out.by_speed.setdefault(e.name, {})
        for i in key:
            k = f"{cases[i].speed:g}"
            sp[k] = sp.get(k, 0.0) + dt_s / len(key)


def _run_work(cfg: ScoreboardConfig, ctl: _Controllers, cases: list[Case], lay: Layout,
              progress: bool) -> _Results:
    """Run every unit of work of ``cfg`` in order, with the progress bar; Ctrl-C stops."""
    out = _Results()
    work = work_units(cfg, cases, len(lay.plants), learning_plants(lay.plants), lay.plants)
    # the bar counts estimated seconds of work (run sets differ in cost by 100x)
    bar = Progress(round(sum(w[2] for w in work)), unit="s of work",
                   enabled=progress and bool(work))
    done_s = 0.0
    pool, remote = _start_remote(cfg, work, cases, lay)
    try:
        for kind, key, secs in work:
            if kind == "controllers":
                _run_controllers(ctl, cases[key], key, lay, out)
                what = f"{cases[key].label} x{cases[key].speed:g}"
            else:
                e = next(x for x in cfg.entries if x.name == kind)
                what = f"{e.name} " + ", ".join(f"{cases[i].label} x{cases[i].speed:g}"
                                                 for i in key)

                def within(frac: float, start: float = done_s, secs: float = secs,
                           what: str = what) -> None:  # the bar moves inside the unit
                    bar.update(round(start + frac * secs), what)

                _run_runner(e, key, cases, lay, remote.get((kind, tuple(key))), out, within)
            done_s += secs
            bar.update(round(done_s), what)
    except KeyboardInterrupt:
        out.complete = False
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(wait=out.complete, cancel_futures=True)
    return out


def _cells(cfg: ScoreboardConfig, ctl: _Controllers, cases: list[Case], lay: Layout,
           res: _Results) -> list[dict[str, Any]]:
    """Return the cell records of every entry, case and plant set that finished."""
    cells = []
    for e in cfg.entries:
        for i, c in enumerate(cases):
            m = res.results.get((e.name, i))
            if m is None or i not in res.denoms:
                continue
            g, label = ctl.ilc_base.get(e.name, (-1, ""))
            for ps, runs in lay.sets.items():
                cells.append(cell_record(e, c, ps, runs, m, res.denoms[i],
                                         res.by_ctrl.get((g, i)), label))
    return cells


def _protocol(cfg: ScoreboardConfig, cal: dict[str, Any], cases: list[Case],
              lay: Layout) -> dict[str, Any]:
    """Return the ``protocol`` record of ``scoreboard.json``."""
    tset = lay.sets.get("test")
    return {
        "references": list(dict.fromkeys(c.label for c in cases)),
        "speeds": [float(k) for k in cfg.speeds],
        "noise_seeds": lay.seeds[lay.sets["nominal"][0]],
        "test_plant_seeds": lay.plant_seeds if tset is not None else [],
        "n_test_plants": 0 if tset is None else tset[0].stop - tset[0].start,
        "test_plant_noise_seed": TEST_PLANT_NOISE_SEED,
        "calibration_id": cal.get("calibration_id"),
        "time_scale": cfg.time_scale(1.0), "quick": bool(cfg.quick),
        "comparable": not cfg.quick, "nominal_only": bool(cfg.nominal_only),
        "noise_floor_ratio": NOISE_FLOOR_RATIO,
        "ratio_to": "smc_ndo, paper gains, same plant and noise seed",
        "nominal_plant": "paper" if cfg.nominal is None else cfg.nominal.to_dict(),
    }


def run_scoreboard(cfg: ScoreboardConfig, *, log: Callable[[str], None] = log_stderr,
                   progress: bool = True) -> dict[str, Any]:
    """Run every entry of ``cfg`` on the test protocol.

    A Ctrl-C stops the run; what finished is returned with ``"complete": false``.

    Parameters
    ----------
    cfg : ScoreboardConfig
    log : callable
        Receives the plan before the run and one line per note.
    progress : bool
        Show a tqdm bar on stderr.

    Returns
    -------
    dict
        The ``scoreboard.json`` content (RMSE in µm / µrad; see docs/scoreboard.md).
    """
    t_start = time.perf_counter()
    cal, cases, lay = prepare(cfg)
    est = estimate_of(cfg, cases, lay)
    log(plan_of(cfg, cases, lay, est))
    for note in cfg.notes:
        log(f"note: {note}")
    ctl = _controllers(cfg, float(StageParams().dt))
    res = _run_work(cfg, ctl, cases, lay, progress)
    if not res.complete:
        log("interrupted: writing the cells that finished")
    cells = _cells(cfg, ctl, cases, lay, res)
    speeds = sorted({c.speed for c in cases})
    timings = res.timings
    timings["total_s"] = time.perf_counter() - t_start
    timings["estimate_s"] = est
    return {
        "format": "ztt-scoreboard/1", "version": __version__, "complete": res.complete,
        "protocol": _protocol(cfg, cal, cases, lay),
        "units": dict(DISPLAY_UNITS),
        "entries": [e.to_dict() for e in cfg.entries],
        "cells": cells,
        "scores": score_records(cells, cfg.entries, speeds),
        "notes": list(cfg.notes),
        "timings": timings,
        "ilc_timings_by_speed": res.by_speed,
    }
