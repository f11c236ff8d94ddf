"""``ztt bench``: the paper's four experiments on the simulated stage, beside its numbers.

:func:`run_bench` runs system identification, the staircase resolution test,
tracking of the evaluation references (Table 3) and the sine hysteresis test,
and returns a :class:`BenchOutcome`: the ``benchmark.json`` content (display
units, paper values beside) and the traces the figures need. Every tracking
cell is the mean over ``seeds`` sensor-noise seeds (one compiled batch per
cell) with its spread; traces are recorded for the first seed only. Progress
goes to a ``log`` callable, one line per run. :func:`write_outputs` writes
``benchmark.json``, ``benchmark.md`` and the PNG figures. The acceptance
block (:mod:`ztt.experiments.acceptance`) holds the paper's claims that the
simulation could fail.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines import Controller, make_controller
from ztt.experiments.acceptance import acceptance, row_summary
from ztt.experiments.agent_rows import (
    agent_tracking,
    base_entry_batch,
    base_row_matches,
    load_bench_agents,
    vs_base,
)
from ztt.experiments.bench_outcome import BenchOutcome
from ztt.experiments.calibrate import HYSTERESIS_CYCLES
from ztt.experiments.closed_loop_tests import (
    TrackingRun,
    open_loop_hysteresis,
    run_hysteresis,
    run_resolution,
    run_tracking,
    run_tracking_seeds,
    sine_reference,
    staircase_reference,
)
from ztt.experiments.figures import write_figures
from ztt.experiments.report import markdown_report
from ztt.experiments.sysid import QUICK_SWEEP_S, SWEEP_S, run_sysid
from ztt_env import StageParams, __version__
from ztt_env._numba_cache import has_compiled_kernels
from ztt_env.calibration import (
    CALIBRATION_NOISE_SEEDS,
    calibrated_reference,
    check_speed,
    load_calibration,
    plant_sha256,
)
from ztt_env.files import write_json_atomic, write_text_atomic
from ztt_env.loop.registry import normalise_name
from ztt_env.metrics import DISPLAY_SCALE, DISPLAY_UNITS, NANO_SCALE, NANO_UNITS, to_display
from ztt_env.paper import AXES, CONTROLLER_KEYS, paper_results
from ztt_env.protocol import TEST_NOISE_SEEDS
from ztt_env.references import EVALUATION_NAMES, REFERENCE_NAMES, Reference, load_reference

__all__ = ["BenchConfig", "BenchOutcome", "run_bench", "write_outputs", "load_plant_file",
           "parse_references", "parse_controllers", "QUICK_TIME_SCALE",
           "FULL_SEEDS", "noise_seeds", "EXPERIMENTS", "parse_experiments"]

#: Quick mode traces each calibrated reference over this fraction of its
#: duration and amplitudes (same speed, a tenth of the samples).
QUICK_TIME_SCALE = 0.1
#: Noise seeds per tracking cell of a full run (``--seeds``): as many as the test protocol's
#: (:data:`ztt_env.protocol.TEST_NOISE_SEEDS`); a quick run uses 1.
FULL_SEEDS = len(TEST_NOISE_SEEDS)
#: The experiments of a run, in the order they run.
EXPERIMENTS = ("sysid", "resolution", "tracking", "hysteresis")
#: Units of every number in ``benchmark.json``.
UNITS = {
    "rmse": DISPLAY_UNITS,
    "resolution": NANO_UNITS,
    "hysteresis_pct": "% of the output range",
    "improvement_pct": "%, 100 (1 - RMSE_SMC-NDO / RMSE_PID)",
    "max_error": DISPLAY_UNITS,
    "resonance_hz": "Hz",
    "hysteresis_frequency_hz": "Hz",
}


def noise_seeds(first: int, n: int) -> list[int]:
    """Return the ``n`` noise seeds ``first, first + 1, ...`` of a run.

    Parameters
    ----------
    first : int
        First seed (``--seed``), >= 0; the figures' traces use it.
    n : int
        Number of seeds per tracking cell (``--seeds``), >= 1.

    Returns
    -------
    list of int
        ``[first, ..., first + n - 1]``.

    Raises
    ------
    ValueError
        If ``n < 1``, ``first < 0``, or a seed is one the calibration was
        fitted on (:data:`~ztt_env.calibration.CALIBRATION_NOISE_SEEDS`).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"seeds={n!r} must be an integer >= 1 (noise seeds per cell)")
    if isinstance(first, bool) or not isinstance(first, (int, np.integer)) or first < 0:
        raise ValueError(f"seed={first!r} must be an integer >= 0")
    seeds = list(range(int(first), int(first) + int(n)))
    used = sorted(set(seeds) & set(CALIBRATION_NOISE_SEEDS))
    if used:
        raise ValueError(f"noise seeds {used} were used by the calibration fit "
                         f"({list(CALIBRATION_NOISE_SEEDS)}); choose --seed outside them")
    return seeds


def parse_controllers(spec: str | Sequence[str]) -> list[str]:
    """Parse ``"pid,smc,smc_ndo"`` (or a list) into ztt controller names.

    Raises
    ------
    ValueError
        On an unknown or repeated name.
    """
    names = spec.split(",") if isinstance(spec, str) else list(spec)
    out = []
    for raw in names:
        key = normalise_name(raw.strip())
        if not key:
            continue
        if key not in CONTROLLER_KEYS:
            raise ValueError(f"unknown controller {raw!r}; allowed: {sorted(CONTROLLER_KEYS)}")
        if key in out:
            raise ValueError(f"controller {raw!r} is given twice")
        out.append(key)
    if not out:
        raise ValueError("no controllers given; allowed: pid, smc, smc_ndo")
    return out


def parse_experiments(spec: str | Sequence[str]) -> tuple[str, ...]:
    """Parse ``"tracking,hysteresis"`` (or a list) into a subset of :data:`EXPERIMENTS`.

    Returns
    -------
    tuple of str
        The experiments given, in :data:`EXPERIMENTS` order.

    Raises
    ------
    ValueError
        On an unknown name or an empty list.
    """
    names = spec.split(",") if isinstance(spec, str) else list(spec)
    keys = [str(n).strip().lower() for n in names if str(n).strip()]
    bad = [k for k in keys if k not in EXPERIMENTS]
    if bad:
        raise ValueError(f"unknown experiment {bad[0]!r}; allowed: {', '.join(EXPERIMENTS)}")
    if not keys:
        raise ValueError(f"no experiments given; allowed: {', '.join(EXPERIMENTS)}")
    return tuple(e for e in EXPERIMENTS if e in keys)


def parse_references(spec: str | Sequence[str]) -> list[str]:
    """Parse ``"star,logo,my_path.csv"`` (or a list) into reference specs.

    Raises
    ------
    ValueError
        On an entry that is neither a reference name nor a ``.csv`` path.
    FileNotFoundError
        On a CSV path that does not exist.

    A CSV file is read once here, so that a file :func:`ztt_env.references.from_csv`
    refuses (wrong columns, a ragged row, ...) fails before any run.
    """
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out = []
    for raw in items:
        item = str(raw).strip()
        if not item:
            continue
        if item in REFERENCE_NAMES:
            out.append(item)
        elif item.lower().endswith(".csv"):
            if not Path(item).is_file():
                raise FileNotFoundError(f"reference file {item!r} does not exist")
            load_reference(item)
            out.append(item)
        else:
            raise ValueError(f"unknown reference {item!r}; allowed: "
                             f"{', '.join(REFERENCE_NAMES)} or a path to a .csv file")
    if not out:
        raise ValueError("no references given; allowed: names "
                         f"({', '.join(REFERENCE_NAMES)}) and/or .csv paths")
    return out


def _read_json(path: str | Path, what: str) -> Any:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what} file {str(p)!r} does not exist")
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} file {str(p)!r} is not valid JSON: {exc}") from None


def load_plant_file(path: str | Path) -> StageParams:
    """Read plant parameters (a JSON of :meth:`StageParams.to_dict`, missing fields default).

    :meth:`ztt_env.StageParams.from_file`, the one reader of ``--plant`` files.
    """
    return StageParams.from_file(path)


@dataclass
class BenchConfig:
    """What ``ztt bench`` runs.

    Attributes
    ----------
    references : list of str
        Reference names and/or CSV paths; the evaluation shapes use the
        calibration.
    controllers : list of str
        ztt controller names (``pid``, ``smc``, ``smc_ndo``).
    gains : dict
        Per controller gains overriding Table 2 (``{}``: the paper's).
    seed : int
        First sensor-noise seed; the figures' traces and every non-tracking
        run use it.
    seeds : int or None
        Noise seeds per tracking cell (``seed, seed + 1, ...``); None: 5 for a
        full run, 1 for a quick one.
    speed : float
        Speed variant ×k of the calibrated references (docs/model.md §4), in
        [1, 100]; the paper's values are at ×1.
    params : StageParams
        The plant.
    plant_file : str or None
        Where ``params`` came from (recorded).
    quick : bool
        Short references (for tests); the numbers are not comparable with the paper.
    calibration : str or None
        Calibration file (``None``: the packaged one).
    experiments : tuple of str
        Subset of :data:`EXPERIMENTS`.
    agents : list of str
        Residual agents (``ztt train`` directories or ``"default"``) run as extra
        tracking rows beside their base controller (``tracking_agents``; not
        Table 3 rows, see :mod:`ztt.experiments.agent_rows`). Needs the ``rl``
        extra and the ``tracking`` experiment.
    """

    references: list[str] = field(default_factory=lambda: list(EVALUATION_NAMES))
    controllers: list[str] = field(default_factory=lambda: list(CONTROLLER_KEYS))
    gains: dict[str, dict[str, float]] = field(default_factory=dict)
    seed: int = 0
    seeds: int | None = None
    speed: float = 1.0
    params: StageParams = field(default_factory=StageParams)
    plant_file: str | None = None
    quick: bool = False
    calibration: str | None = None
    experiments: tuple[str, ...] = ("sysid", "resolution", "tracking", "hysteresis")
    agents: list[str] = field(default_factory=list)


def _axes(values: np.ndarray, scale: float = 1.0) -> dict[str, float]:
    return {ax: float(values[i] * scale) for i, ax in enumerate(AXES)}


def _reference_for(spec: str, cfg: BenchConfig, cal: dict[str, Any]) -> Reference:
    scale = QUICK_TIME_SCALE if cfg.quick else 1.0
    if spec in cal["references"]:
        return calibrated_reference(spec, cal, time_scale=scale, speed=cfg.speed,
                                    dt=cfg.params.dt)
    if cfg.speed != 1.0:
        raise ValueError(f"--speed: {cfg.speed:g} applies to the calibrated references "
                         f"({', '.join(sorted(cal['references']))}); {spec!r} is not one")
    if spec == "random":  # a held-out curve, reproducible under --seed
        return load_reference(spec, dt=cfg.params.dt, seed=cfg.seed)
    if spec in REFERENCE_NAMES:
        return load_reference(spec, dt=cfg.params.dt)
    return load_reference(spec, dt_out=cfg.params.dt)


def _ref_key(spec: str) -> str:
    """Return the result key of a reference spec.

    A name stays itself; a CSV gets its file stem, prefixed ``csv:`` if it
    shadows a built-in name (so a user ``star.csv`` never gets the paper's
    star values).
    """
    if spec in REFERENCE_NAMES:
        return spec
    stem = Path(spec).stem
    return f"csv:{stem}" if stem in REFERENCE_NAMES else stem


def _paper_max_error(paper: dict[str, Any], name: str, key: str) -> dict[str, float] | None:
    """Return the paper's SMC-NDO max tracking errors (star, spiral) in µm / µrad, or None."""
    table = paper["max_tracking_error_smcndo"].get(name)
    if key != "SMC-NDO" or not isinstance(table, dict) or "Z_nm" not in table:
        return None
    return {"Z": table["Z_nm"] * 1e-3, "theta_x": table["theta_x_nrad"] * 1e-3,
            "theta_y": table["theta_y_nrad"] * 1e-3}


def _calibration_applies(cfg: BenchConfig, cal: dict[str, Any]) -> tuple[bool, str]:
    """Whether the calibration was fitted for this plant and the paper's PID gains."""
    if cal.get("plant_sha256") != plant_sha256(cfg.params):
        return False, "the calibration was fitted on another plant"
    if "pid" in cfg.gains:
        return False, "PID gains differ from Table 2, which the calibration was fitted with"
    return True, "fitted for this plant and the Table 2 PID gains"


def _spread(values: np.ndarray, scale: float = DISPLAY_SCALE) -> dict[str, Any]:
    """Mean, sample standard deviation, min and max over seeds per axis (display units)."""
    v = np.asarray(values, dtype=float) * scale  # (n_seeds, 3)
    sd = v.std(axis=0, ddof=1) if v.shape[0] > 1 else np.zeros(3)
    return {"mean": _axes(v.mean(axis=0)), "sd": _axes(sd), "min": _axes(v.min(axis=0)),
            "max": _axes(v.max(axis=0))}


def _tracking_entry(run: TrackingRun, batch: Any, seeds: list[int],
                    paper: dict[str, float] | None) -> dict[str, Any]:
    """One Table 3 cell: metrics as the mean over ``seeds`` and their spread, paper beside."""
    rm = _axes(batch.rmse_measured.mean(axis=0), DISPLAY_SCALE)
    return {
        "rmse_measured": rm,
        "rmse_true": _axes(batch.rmse_true.mean(axis=0), DISPLAY_SCALE),
        "max_error": _axes(batch.max_error_measured.mean(axis=0), DISPLAY_SCALE),
        "max_error_true": _axes(batch.max_error_true.mean(axis=0), DISPLAY_SCALE),
        "seeds": list(seeds),
        "spread": {"rmse_measured": _spread(batch.rmse_measured),
                   "rmse_true": _spread(batch.rmse_true),
                   "max_error": _spread(batch.max_error_measured)},
        "figure_seed": {"seed": seeds[0], "rmse_measured": to_display(run.metrics.rmse_measured)},
        "paper_rmse": paper,
        "ratio_to_paper": ({ax: rm[ax] / paper[ax] for ax in AXES} if paper else None),
        "effort_rms": _axes(batch.effort_rms.mean(axis=0)),
        "saturation_count": int(batch.saturation_count.sum()),
        "probe_out_count": int(batch.probe_out_count.sum()),
        "diverged": bool(batch.diverged.any() or run.diverged),
    }


@dataclass
class _Run:
    """What the experiments of one :func:`run_bench` share.

    Attributes
    ----------
    cfg : BenchConfig
    ctrls : dict
        ``{controller key: Controller}`` of the rows, in row order.
    seeds : list of int
        Noise seeds of a tracking cell; ``seeds[0]`` gives the traces.
    paper : dict
        :func:`~ztt_env.paper.paper_results`.
    out : BenchOutcome
        Filled as the experiments finish (``out.data``: ``benchmark.json``).
    step : callable
        ``step(label, t0)``: logs one finished task, begun at ``t0`` [s,
        :func:`time.perf_counter`].
    """

    cfg: BenchConfig
    ctrls: dict[str, Controller]
    seeds: list[int]
    paper: dict[str, Any]
    out: BenchOutcome
    step: Callable[[str, float], None]

    @property
    def data(self) -> dict[str, Any]:
        """The ``benchmark.json`` content so far."""
        return self.out.data


def _agent_rows(run: _Run, bench_agents: list[tuple[str, str, Any]], name: str,
                ref: Reference) -> None:
    """Run each agent on ``ref`` and put its cell, beside its base's, in ``tracking_agents``."""
    cfg, seeds, data = run.cfg, run.seeds, run.data
    for label, _path, agent in bench_agents:
        t0 = time.perf_counter()
        trun, batch = agent_tracking(agent, ref, cfg.params, seeds)
        run.out.agent_tracking.setdefault(name, {})[label] = trun
        entry = _tracking_entry(trun, batch, seeds, None)
        del entry["paper_rmse"], entry["ratio_to_paper"]  # not a Table 3 row
        row = base_row_matches(agent, [c for c in cfg.controllers], cfg.gains)
        if row is not None and row in data["tracking"][name]:
            base = data["tracking"][name][row]
            entry["base"] = {"row": row, "source": "the bench row"}
        else:  # the base with the agent's own gains is not a bench row: run it alone
            bb = base_entry_batch(agent, ref, cfg.params, seeds)
            base = {"rmse_true": _axes(bb.rmse_true.mean(axis=0), DISPLAY_SCALE),
                    "rmse_measured": _axes(bb.rmse_measured.mean(axis=0), DISPLAY_SCALE),
                    "saturation_count": int(bb.saturation_count.sum())}
            entry["base"] = {"row": CONTROLLER_KEYS.get(agent.config.base, agent.config.base),
                             "source": "run alone with the agent's gains",
                             "rmse_true": base["rmse_true"],
                             "rmse_measured": base["rmse_measured"],
                             "saturation_count": base["saturation_count"]}
        entry["vs_base"] = vs_base(entry, base)
        data.setdefault("tracking_agents", {}).setdefault(name, {})[label] = entry
        run.step(f"tracking: {name[:14]}, {label}, {len(seeds)} seeds", t0)


def _references(cfg: BenchConfig, cal: dict[str, Any]) -> tuple[dict[str, Reference],
                                                                 dict[str, Any]]:
    """Build every tracking reference of ``cfg`` (so a bad CSV fails before minutes of runs).

    Returns
    -------
    dict
        ``{result key: Reference}`` in the order given.
    dict
        ``{result key: the reference's record}`` for ``benchmark.json``
        (source, duration [s], amplitude in display units, ...).

    Raises
    ------
    ValueError
        Two references that would share a result key, or as :func:`_reference_for`.
    """
    refs: dict[str, Reference] = {}
    info: dict[str, Any] = {}
    for spec in cfg.references:
        key = _ref_key(spec)
        if key in refs:
            same = [x for x in cfg.references if _ref_key(x) == key]
            raise ValueError(f"--references: {same} would share the result key {key!r} (a "
                             "CSV appears under its file stem); rename one")
        ref = _reference_for(spec, cfg, cal)
        refs[key] = ref
        amp = ref.info.get("amplitude")
        info[key] = {
            "source": ("calibrated" if spec in cal["references"]
                       else "shape defaults" if spec in REFERENCE_NAMES else f"csv {spec}"),
            "paper_reference": spec in EVALUATION_NAMES,
            "duration_s": float(ref.duration), "metric_start": ref.metric_start,
            "amplitude": None if amp is None else to_display(np.asarray(amp)),
        }
    return refs, info


def _header(cfg: BenchConfig, seeds: list[int], ctrls: dict[str, Controller],
            ref_info: dict[str, Any], bench_agents: list[tuple[str, str, Any]],
            cal: dict[str, Any]) -> dict[str, Any]:
    """Return the start of ``benchmark.json``: what was run, on what, with which calibration."""
    applies, why = _calibration_applies(cfg, cal)
    return {
        "version": __version__, "seed": cfg.seed, "seeds": seeds, "speed": float(cfg.speed),
        "quick": cfg.quick, "time_scale": QUICK_TIME_SCALE if cfg.quick else 1.0,
        "plant": cfg.plant_file or "default StageParams()",
        "controllers": list(ctrls),
        "gains": {CONTROLLER_KEYS[c]: (cfg.gains[c] if c in cfg.gains else "paper Table 2")
                  for c in cfg.controllers},
        "units": UNITS,
        "references": ref_info,
        **({"agents": {label: {"path": path, "base": a.config.base, "algo": a.config.algo,
                               "gains": a.config.gains or "paper Table 2",
                               "residual_scale": list(a.residual_scale)}
                       for label, path, a in bench_agents}} if bench_agents else {}),
        "calibration": {
            "id": cal.get("calibration_id"),
            "applies": applies,
            "applies_reason": why,
            "file": cfg.calibration or "packaged (ztt_env/data/calibration.json)",
            "fitted": ("reference durations and amplitudes, to the PID row of Table 3 only"
                       if applies else f"nothing for this run: {why}"),
            "predicted": ("the SMC and SMC-NDO rows, improvement %, hysteresis, resolution, "
                          "sysid" if applies else "every number"),
            "noise_seeds": cal.get("noise_seeds"),
            "references": cal["references"],
            "hysteresis": cal["hysteresis"],
        },
    }


def _n_tasks(cfg: BenchConfig, n_ctrls: int, n_agents: int) -> int:
    """Return the number of progress lines of a run (one per run of a controller or agent)."""
    n_track = (len(cfg.references) * (n_ctrls + n_agents)
               if "tracking" in cfg.experiments else 0)
    return (("sysid" in cfg.experiments) * 1 + ("resolution" in cfg.experiments) * n_ctrls
            + n_track + ("hysteresis" in cfg.experiments) * (n_ctrls + 1))


def _sysid(run: _Run, log: Callable[[str], None]) -> None:
    """Run the chirp identification into ``data["sysid"]``."""
    out = run.out
    t0 = time.perf_counter()
    out.sysid = run_sysid(run.cfg.params, run.cfg.seed,
                          sweep_s=QUICK_SWEEP_S if run.cfg.quick else SWEEP_S)
    run.data["sysid"] = out.sysid.to_dict()
    run.step("sysid: chirp, FRF and TF fit", t0)
    if out.sysid.probe_out_count:
        log(f"warning: sysid: a probe left its range on {out.sysid.probe_out_count} "
            "samples; the FRF is not that of the linear range")


def _resolution(run: _Run) -> None:
    """Run the staircase test per controller into ``data["resolution"]`` [nm, nrad]."""
    cfg, data = run.cfg, run.data
    stair = staircase_reference(cfg.quick, cfg.params.dt)
    data["resolution"], data["resolution_true"] = {}, {}
    test = run.paper["staircase_resolution_test"]
    best, step_size = test["minimum_resolution_smcndo"], test["step_size"]
    data["resolution_paper"] = {"Z": best["Z_nm"], "theta_x": best["theta_x_nrad"],
                                "theta_y": best["theta_y_nrad"]}
    data["resolution_step"] = {"Z": step_size["Z_nm"],
                               "theta_x": step_size["theta_nrad"],
                               "theta_y": step_size["theta_nrad"]}
    for key, ctrl in run.ctrls.items():
        t0 = time.perf_counter()
        res = run_resolution(stair, ctrl, cfg.params, cfg.seed)
        run.out.resolution[key] = res
        data["resolution"][key] = _axes(res.resolution_measured, NANO_SCALE)
        data["resolution_true"][key] = _axes(res.resolution_true, NANO_SCALE)
        run.step(f"resolution: staircase, {key}", t0)


def _tracking(run: _Run, refs: dict[str, Reference],
              bench_agents: list[tuple[str, str, Any]]) -> None:
    """Track every reference with every controller (and agent) over the seeds: Table 3."""
    cfg, data, seeds = run.cfg, run.data, run.seeds
    data["tracking"], data["improvement_pct"] = {}, {}
    for name, ref in refs.items():
        t3 = run.paper["table3_rmse"].get(name) if name in EVALUATION_NAMES else None
        for key, ctrl in run.ctrls.items():
            t0 = time.perf_counter()
            trun = run_tracking(ref, ctrl, cfg.params, seeds[0])
            batch = run_tracking_seeds(ref, ctrl, cfg.params, seeds)
            run.out.tracking.setdefault(name, {})[key] = trun
            entry = _tracking_entry(trun, batch, seeds, dict(t3[key]) if t3 else None)
            pmax = _paper_max_error(run.paper, name, key)
            if pmax is not None:
                entry["paper_max_error"] = pmax
            data["tracking"].setdefault(name, {})[key] = entry
            run.step(f"tracking: {name[:14]}, {key}, {len(seeds)} seeds", t0)
        if bench_agents:
            _agent_rows(run, bench_agents, name, ref)
        tr = data["tracking"][name]
        if "PID" in tr and "SMC-NDO" in tr:
            data["improvement_pct"][name] = {
                ax: {"sim": 100.0 * (1.0 - tr["SMC-NDO"]["rmse_measured"][ax]
                                     / tr["PID"]["rmse_measured"][ax]),
                     "paper": (t3["improvement_pct_smcndo_vs_pid"][ax] if t3 else None)}
                for ax in AXES}


def _hysteresis(run: _Run, cal: dict[str, Any]) -> None:
    """Run the sine hysteresis test per controller and the open-loop piezo loop [%]."""
    cfg, data = run.cfg, run.data
    hcal = cal["hysteresis"]
    sine = sine_reference(float(hcal["frequency_hz"]),
                          int(hcal.get("n_cycles", HYSTERESIS_CYCLES)), cfg.quick, cfg.params.dt)
    data["hysteresis_pct"], data["hysteresis_pct_true"] = {}, {}
    data["hysteresis_test"] = {"frequency_hz": sine.info["options"]["frequency"],
                               "n_cycles": sine.info["options"]["n_cycles"],
                               "frequency_source": (
                                   "quick: 0.5 Hz (not the calibrated one)"
                                   if cfg.quick else "calibrated to the PID row"),
                               "amplitude": to_display(np.asarray(sine.info["amplitude"]))}
    for key, ctrl in run.ctrls.items():
        t0 = time.perf_counter()
        hrun = run_hysteresis(sine, ctrl, cfg.params, cfg.seed)
        run.out.hysteresis[key] = hrun
        pap = run.paper["hysteresis_max_pct"].get(key, {})
        data["hysteresis_pct"][key] = {
            ax: {"sim": float(hrun.pct_measured[i]), "paper": pap.get(ax)}
            for i, ax in enumerate(AXES)}
        data["hysteresis_pct_true"][key] = _axes(hrun.pct_true)
        run.step(f"hysteresis: sine, {key}", t0)
    t0 = time.perf_counter()
    run.out.open_loop = open_loop_hysteresis(cfg.params, cfg.quick)
    data["hysteresis_open_loop_pct"] = run.out.open_loop.width_pct
    run.step("hysteresis: open-loop piezo loop", t0)


#: Time of ``ztt bench`` with the kernels cached, full and ``--quick`` [s of one core]:
#: the default run took 14 s of CPU time (`/usr/bin/time`), ``--quick`` 7 s.
FULL_WARM_S, QUICK_WARM_S = 30, 10


def run_bench(cfg: BenchConfig, log: Callable[[str], None] = print) -> BenchOutcome:
    """Run the benchmark; Ctrl-C returns what finished (``complete=False``).

    Parameters
    ----------
    cfg : BenchConfig
    log : callable
        Receives progress lines.

    Returns
    -------
    BenchOutcome

    Raises
    ------
    ValueError
        On a bad seed, speed, experiment, reference or agent, before any run.
    """
    t_start = time.perf_counter()
    n_seeds = cfg.seeds if cfg.seeds is not None else (1 if cfg.quick else FULL_SEEDS)
    seeds = noise_seeds(cfg.seed, n_seeds)
    check_speed(cfg.speed)
    cal_data = load_calibration(cfg.calibration)
    ctrls: dict[str, Controller] = {
        CONTROLLER_KEYS[c]: make_controller(c, cfg.gains.get(c), dt=cfg.params.dt)
        for c in cfg.controllers
    }
    bad = [e for e in cfg.experiments if e not in EXPERIMENTS]
    if bad:
        raise ValueError(f"unknown experiment {bad[0]!r}; allowed: {', '.join(EXPERIMENTS)}")
    bench_agents: list[tuple[str, str, Any]] = []
    if cfg.agents:
        if "tracking" not in cfg.experiments:
            raise ValueError("--agent adds tracking rows: include 'tracking' in the experiments")
        bench_agents = load_bench_agents(list(cfg.agents))  # fails before any run
    refs, ref_info = _references(cfg, cal_data) if "tracking" in cfg.experiments else ({}, {})
    out = BenchOutcome(data=_header(cfg, seeds, ctrls, ref_info, bench_agents, cal_data))
    n_tasks, done = _n_tasks(cfg, len(ctrls), len(bench_agents)), 0

    def step(label: str, t0: float) -> None:
        nonlocal done
        done += 1
        log(f"[{done:2d}/{n_tasks}] {label:34s} {time.perf_counter() - t0:6.2f} s "
            f"(total {time.perf_counter() - t_start:6.1f} s)")

    log(f"ztt bench: {n_tasks} run{'' if n_tasks == 1 else 's'} ({', '.join(cfg.experiments)}"
        f"{', quick' if cfg.quick else ''}), about "
        f"{QUICK_WARM_S if cfg.quick else FULL_WARM_S} s of one core with the compiled "
        "simulator cached" + ("" if has_compiled_kernels() else
                              "; none is cached yet: compiling it first (a few minutes, once "
                              "per machine and source version)"))
    run = _Run(cfg, ctrls, seeds, paper_results(), out, step)
    try:
        if "sysid" in cfg.experiments:
            _sysid(run, log)
        if "resolution" in cfg.experiments:
            _resolution(run)
        if "tracking" in cfg.experiments:
            _tracking(run, refs, bench_agents)
        if "hysteresis" in cfg.experiments:
            _hysteresis(run, cal_data)
        out.complete = True
    except KeyboardInterrupt:
        log("interrupted: keeping the runs that finished")
    data = out.data
    data["complete"] = out.complete
    if "tracking" in data and float(cfg.speed) == 1.0:  # Table 3 is at x1
        data["row_summary"] = row_summary(data)
    data["acceptance"] = acceptance(data)
    data["elapsed_s"] = time.perf_counter() - t_start
    return out


def write_outputs(out: BenchOutcome, out_dir: str | Path, figures: bool = True) -> list[Path]:
    """Write ``benchmark.json``, ``benchmark.md`` and (if ``figures``) the PNGs.

    The JSON and Markdown are written first and atomically, so an interrupted
    figure step still leaves the numbers.

    Parameters
    ----------
    out : BenchOutcome
    out_dir : str or Path
        Created if needed.
    figures : bool
        Also write the PNG figures (needs matplotlib).

    Returns
    -------
    list of Path
        The files written.
    """
    d = Path(out_dir)
    written = [write_json_atomic(d / "benchmark.json", out.data),
               write_text_atomic(d / "benchmark.md", markdown_report(out.data) + "\n")]
    if figures:
        written += write_figures(out, d)
    return written
