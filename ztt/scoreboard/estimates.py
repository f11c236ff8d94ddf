"""The rough wall time of a scoreboard run, printed before it starts, and its units of work.

The rates below are of one core of the machine class the project runs on,
with a warm numba cache; they order the work and size the progress bar,
and the plan line calls the estimate rough.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from ztt.scoreboard.config import Case, Layout, ScoreboardConfig, prepare
from ztt_env import StageParams

#: Bytes of the residuals one agent call may hold (runs × samples × 3 float64): the
#: references and speeds of an agent are grouped into calls up to this.
AGENT_BATCH_BYTES = 1.2e9


# rough rates of this machine class (one core), for the estimate printed before a run
_CONTROLLER_STEPS_PER_S = 8e6   # batched closed-loop plant-steps per second
_AGENT_STEP_S = 4e-4            # one step of the vector env and the policy, any batch size
_AGENT_LOAD_S = 6.0             # import torch and SB3, load an agent
_ILC_IDENT_RUNS = 52            # identification runs of the default ILC design
_ILC_QUICK_IDENT_RUNS = 26      # ... of ILC_QUICK_DESIGN
_PLAN_IDENT_RUNS = 26           # ... of a plan (baselines.plan.PLAN_DESIGN)
_PLAN_TRIALS = 10               # learning trials of a plan (baselines.plan.PLAN_DESIGN)
_PLAN_CASE_S = 0.5              # fit and learning filter of one plan
_ILC_CASE_S = 1.0               # fit and learning filter of one reference
_ILC_STEP_S = 1.6e-7            # one recorded closed-loop step
_ILC_UPDATE_S = 1.5e-6          # one learning update, per sample of the trial
_SPAWN_S = 4.0                  # start a learned entries' process, import, load the cached kernels
_TWIN_FIT_S = 12.0              # play the default experiment on a plant and fit its twin

#: Entry kinds that learn a feed-forward and run in processes of their own (:func:`parallel`).
LEARNED_KINDS: tuple[str, ...] = ("ilc", "twin")
#: Processes the learned entries' units of work share, beside the rest of the run: two,
#: so that on two cores the second core is not left idle once the rest is done.
LEARNED_WORKERS = 2


def agent_groups(cases: list[Case], n_runs: int) -> list[list[int]]:
    """Group case indices for batched runners, longest first, up to :data:`AGENT_BATCH_BYTES`."""
    order = sorted(range(len(cases)), key=lambda i: -cases[i].reference.n_steps)
    groups: list[list[int]] = []
    for i in order:
        if groups:
            g = groups[-1]
            longest = cases[g[0]].reference.n_steps
            if (len(g) + 1) * n_runs * longest * 24 <= AGENT_BATCH_BYTES:
                g.append(i)
                continue
        groups.append([i])
    return groups


def learning_plants(plants: Sequence[StageParams]) -> int:
    """Distinct plants an ILC entry learns on (the noise-free copies play those)."""
    return len({p for p in plants if p.sensor_noise or p.quantization}) or len(set(plants))


def work_units(cfg: ScoreboardConfig, cases: list[Case], n_runs: int,
               n_learn: int | None = None, plants: Sequence[StageParams] = ()
               ) -> list[tuple[str, Any, float]]:
    """Return the units of work in order, with rough seconds: ``(kind, key, seconds)``.

    The first twin entry's first unit carries the fits of the twins of ``plants`` not
    cached (the twin entries share their twins).
    """
    fitted = False
    ctrl = [e for e in cfg.entries if e.runner is None]
    n_ctrl = len(ctrl) + (0 if any(e.is_paper_smc_ndo for e in ctrl) else 1)
    work: list[tuple[str, Any, float]] = []
    for i, c in enumerate(cases):
        work.append(("controllers", i, n_ctrl * n_runs * c.reference.n_steps
                     / _CONTROLLER_STEPS_PER_S))
    for e in cfg.entries:
        if e.runner is None:
            continue
        if e.batch_runs:
            compiled = getattr(e.runner, "compiled", False)
            for g in agent_groups(cases, n_runs):
                steps = cases[g[0]].reference.n_steps
                replay = sum(cases[i].reference.n_steps for i in g) * n_runs
                policy = 0.0 if compiled else steps * _AGENT_STEP_S  # a policy call per step
                work.append((e.name, g, policy + replay / _CONTROLLER_STEPS_PER_S))
        else:  # ILC or a twin's plan: identification, trials per learning plant, evaluation
            # ILC identifies once, on its design plant; a plan, in every learning plant's twin
            twin = e.kind == "twin"  # a plan: its own identification and trials
            trials = _PLAN_TRIALS if twin else (e.trials or 1)
            nl = n_runs if n_learn is None else n_learn
            ident = (nl * _PLAN_IDENT_RUNS if twin else _ILC_QUICK_IDENT_RUNS
                     if e.ilc_design == "quick" else _ILC_IDENT_RUNS)
            case_s = nl * _PLAN_CASE_S if twin else _ILC_CASE_S
            fits = 0.0 if fitted else cold_fits(e, plants) * _TWIN_FIT_S
            fitted = fitted or twin
            for i, c in enumerate(cases):
                if not e.runs_at(c.speed):
                    continue
                ns = c.reference.n_steps
                runs = ident + nl * (trials + 1) + n_runs
                work.append((e.name, [i], fits + case_s + runs * ns * _ILC_STEP_S
                             + nl * trials * ns * _ILC_UPDATE_S))
                fits = 0.0
    return work


def cold_fits(e: Any, plants: Sequence[StageParams]) -> int:
    """Return the twins entry ``e`` must fit for ``plants`` (0 for an entry that fits none)."""
    count = getattr(e.runner, "cold_fits", None)
    return int(count(plants)) if count is not None and plants else 0


def parallel(cfg: ScoreboardConfig) -> bool:
    """Whether the ILC and twin entries run in processes of their own (:func:`_start_remote`)."""
    return bool(cfg.ilc_process and (os.cpu_count() or 1) >= 2
                and any(e.kind in LEARNED_KINDS for e in cfg.entries))


def estimate_of(cfg: ScoreboardConfig, cases: list[Case], lay: Layout) -> float:
    """Return the rough wall time of ``cfg``'s cases on ``lay`` [s]."""
    load = _AGENT_LOAD_S if any(e.kind == "agent" for e in cfg.entries) else 0.0
    work = work_units(cfg, cases, len(lay.plants), learning_plants(lay.plants), lay.plants)
    ilc = {e.name for e in cfg.entries if e.kind in LEARNED_KINDS}
    units = [w[2] for w in work if w[0] in ilc]
    mine = sum(units)
    rest = load + sum(w[2] for w in work if w[0] not in ilc)
    if not parallel(cfg):
        return rest + mine
    # the learned units share their processes; all processes share the cores
    workers = min(LEARNED_WORKERS, len(units)) or 1
    cores = min(os.cpu_count() or 1, 1 + workers)
    return max(rest, mine / workers + _SPAWN_S, max(units, default=0.0) + _SPAWN_S,
               (rest + mine) / cores + _SPAWN_S)


def estimate_seconds(cfg: ScoreboardConfig) -> float:
    """Return a rough wall time of ``cfg`` on one core [s] (a warm numba cache)."""
    _, cases, lay = prepare(cfg)
    return estimate_of(cfg, cases, lay)


def _duration_text(s: float) -> str:
    return "1 s or less" if s < 1.5 else f"{s:.0f} s" if s < 90 else f"{s / 60:.0f} min"


def plan_of(cfg: ScoreboardConfig, cases: list[Case], lay: Layout, est: float) -> str:
    """Return the two lines printed before a run: what runs, and the estimate ``est`` [s]."""
    refs = list(dict.fromkeys(c.label for c in cases))
    n_nom = lay.sets["nominal"][0].stop
    sets = [f"nominal ({n_nom} noise seed{'s' if n_nom > 1 else ''})"]
    if "test" in lay.sets:
        a, _ = lay.sets["test"]
        sets.append(f"{a.stop - a.start} test plants")
    n_e = len(cfg.entries)
    fits = max((cold_fits(e, lay.plants) for e in cfg.entries), default=0)
    cold = (f"\nfirst the twin entries fit {fits} twin{'s' if fits > 1 else ''} (about "
            f"{_duration_text(fits * _TWIN_FIT_S)}; kept for the next run)" if fits else "")
    return (f"scoreboard: {n_e} entr{'y' if n_e == 1 else 'ies'} "
            f"({', '.join(e.name for e in cfg.entries)}), {len(refs)} reference"
            f"{'' if len(refs) == 1 else 's'} ({', '.join(refs)}) at "
            f"{', '.join(f'x{k:g}' for k in cfg.speeds)}, on {' and '.join(sets)}, each run "
            f"also noise-free: {len(lay.plants)} runs per entry, reference and speed"
            + (" [quick: numbers not comparable]" if cfg.quick else "")
            + f"\nestimated time: about {_duration_text(est)} (rough: warm numba cache, "
            + ("ILC and twins in processes of their own)" if parallel(cfg) else "one core)")
            + cold)


def plan_text(cfg: ScoreboardConfig) -> str:
    """Describe what ``cfg`` runs and how long it should take, in two lines."""
    _, cases, lay = prepare(cfg)
    return plan_of(cfg, cases, lay, estimate_of(cfg, cases, lay))

