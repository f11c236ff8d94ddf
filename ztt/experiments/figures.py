"""PNG figures of a benchmark run, laid out like the paper's (needs matplotlib, ``plot`` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ztt.experiments.bench_outcome import BenchOutcome
from ztt_env.metrics import DISPLAY_SCALE, NANO_SCALE
from ztt_env.paper import AXES, AXIS_LABELS, AXIS_NAMES, paper_results
from ztt_env.traces import decimate

__all__ = ["write_figures"]

_COLOR = {"PID": "tab:red", "SMC": "tab:orange", "SMC-NDO": "tab:blue"}
_DPI = 110
#: Points of a trace drawn in a 3D plot at the most (they are slow to draw).
_MAX_3D_POINTS = 1500


def _plt():
    import matplotlib  # matplotlib loads only when a figure is drawn (slow to import)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _safe(name: str) -> str:
    """Return ``name`` usable in a file name (``csv:star`` → ``csv_star``)."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _save(fig, path: Path) -> Path:
    """Lay out, write and close ``fig``; return ``path``.

    Fixed margins instead of ``tight_layout``, which draws the figure twice
    (half the time of ``ztt bench --quick`` went there).
    """
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.13, top=0.92, wspace=0.38,
                        hspace=0.32)
    fig.savefig(path, dpi=_DPI)
    _plt().close(fig)
    return path


def _trajectories(out: BenchOutcome, path: Path) -> Path | None:
    plt = _plt()
    from matplotlib.ticker import MaxNLocator  # matplotlib: slow to import, as in _plt
    refs = [name for name, runs in out.tracking.items() if runs]
    if not refs:
        return None
    fig = plt.figure(figsize=(14, 3.4 * len(refs)))
    grid = fig.add_gridspec(len(refs), 4, width_ratios=[1.25, 1, 1, 1], wspace=0.42,
                            hspace=0.38, left=0.02, right=0.98, bottom=0.09, top=0.95)
    for r, name in enumerate(refs):
        runs = out.tracking[name]
        key = "SMC-NDO" if "SMC-NDO" in runs else next(iter(runs))
        run = runs[key]
        thin = decimate(run.ref.shape[0], _MAX_3D_POINTS)
        ref, q = run.ref[thin] * DISPLAY_SCALE, run.q_meas[thin] * DISPLAY_SCALE
        ax = fig.add_subplot(grid[r, 0], projection="3d")
        ax.plot(ref[:, 1], ref[:, 2], ref[:, 0], "k-", lw=0.8, label="reference")
        ax.plot(q[:, 1], q[:, 2], q[:, 0], "-", color=_COLOR.get(key, "tab:blue"), lw=0.6,
                label=key)
        ax.tick_params(labelsize=6, pad=0)
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):  # few ticks: their labels do not touch
            axis.set_major_locator(MaxNLocator(4))
        # labels clear of the tick labels, and the panel clear of the next one
        ax.set_xlabel("θx [µrad]", fontsize=8, labelpad=-2)
        ax.set_ylabel("θy [µrad]", fontsize=8, labelpad=-2)
        ax.set_zlabel("Z [µm]", fontsize=8, labelpad=-3)
        ax.set_box_aspect(None, zoom=0.88)
        ax.set_title(name)
        for c, (i, j) in enumerate([(1, 2), (1, 0), (2, 0)]):
            a = fig.add_subplot(grid[r, 1 + c])
            a.plot(ref[:, i], ref[:, j], "k-", lw=0.8)
            a.plot(q[:, i], q[:, j], "-", color=_COLOR.get(key, "tab:blue"), lw=0.6)
            a.set_xlabel(AXIS_LABELS[AXES[i]])
            a.set_ylabel(AXIS_LABELS[AXES[j]])
        if r == 0:
            ax.legend(loc="upper left", fontsize=7)
    fig.savefig(path, dpi=_DPI)  # the grid sets the margins
    plt.close(fig)
    return path


def _scored_range(runs: list, i: int) -> tuple[float, float]:
    """Return the y-range of axis ``i``'s error over the scored window of ``runs``, padded."""
    vals = np.concatenate([r.err_meas[r.t >= r.t_scored, i] for r in runs]) * DISPLAY_SCALE
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return -1.0, 1.0
    lo, hi = float(vals.min()), float(vals.max())
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1e-9)
    return lo - pad, hi + pad


def _errors(out: BenchOutcome, name: str, path: Path) -> Path:
    """Per-axis measured-pose error, one column per controller, each panel on its own scale.

    The controllers' errors differ by up to 100x (PID against SMC-NDO), so on
    one shared scale the smallest is a flat line; each panel's y-range is its
    own scored window's (not the lead-in's) and its title gives the RMSE.
    """
    plt = _plt()
    runs = out.tracking[name]
    n = len(runs)
    fig, axs = plt.subplots(3, n, figsize=(4.2 * n + 1.0, 7), sharex=True, squeeze=False)
    t0 = next(iter(runs.values())).t_scored
    for c, (key, run) in enumerate(runs.items()):
        scored = run.t >= run.t_scored
        for i, ax in enumerate(AXES):
            a = axs[i, c]
            e = run.err_meas[:, i] * DISPLAY_SCALE
            a.plot(run.t, e, lw=0.6, color=_COLOR.get(key))
            a.set_ylim(*_scored_range([run], i))
            if t0 > 0:  # the lead-in: not scored, its transient may leave the range
                a.axvspan(0.0, t0, color="0.92", zorder=0,
                          label="lead-in (not scored)" if i == 0 and c == 0 else None)
            rms = float(np.sqrt(np.nanmean(e[scored] ** 2))) if scored.any() else float("nan")
            a.set_title(f"{key}, {AXIS_NAMES[ax]}: RMSE {rms:.3g}", fontsize=9)
            if c == 0:
                a.set_ylabel("error " + AXIS_LABELS[ax])
            a.tick_params(labelsize=7)
            a.grid(alpha=0.3)
        axs[-1, c].set_xlabel("t [s]")
    if t0 > 0:
        axs[0, 0].legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.12),
                         frameon=False)
    fig.suptitle(f"{name}: measured-pose error per controller (each panel on its own scale: "
                 "the scored window's)", fontsize=10)
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.08, top=0.86, wspace=0.3, hspace=0.4)
    fig.savefig(path, dpi=_DPI)
    _plt().close(fig)
    return path


def _hysteresis(out: BenchOutcome, path: Path) -> Path | None:
    if not out.hysteresis:
        return None
    plt = _plt()
    runs = out.hysteresis
    n_col = 4 if out.open_loop else 3
    # one row per controller: the loop of measured - reference against the reference, each
    # on its own scale (on measured against reference, a loop of 0.1 % is a line)
    fig, axs = plt.subplots(len(runs), n_col, figsize=(4 * n_col, 2.9 * len(runs)),
                            squeeze=False)
    for r, (key, run) in enumerate(runs.items()):
        for i, ax in enumerate(AXES):
            a = axs[r, i]
            ref = run.ref[:, i] * DISPLAY_SCALE
            a.plot(ref, (run.q_meas[:, i] - run.ref[:, i]) * DISPLAY_SCALE, lw=0.7,
                   color=_COLOR.get(key))
            a.axhline(0.0, color="0.6", lw=0.6)
            a.set_title(f"{key}, {AXIS_NAMES[ax]}: hysteresis {run.pct_measured[i]:.3g} %",
                        fontsize=9)
            a.set_ylabel(f"measured − ref. {AXIS_LABELS[ax]}", fontsize=8)
            a.tick_params(labelsize=7)
            if r == len(runs) - 1:
                a.set_xlabel("reference " + AXIS_LABELS[ax], fontsize=8)
    if out.open_loop:
        a = axs[0, 3]
        for label, (v, d) in out.open_loop.curves.items():
            width = out.open_loop.width_pct[label]
            a.plot(v, d * DISPLAY_SCALE, lw=0.8, label=f"{label}: {width:.1f} %")
        a.set_xlabel("voltage [V]", fontsize=8)
        a.set_ylabel("stroke, actuator 1 [µm]", fontsize=8)
        a.set_title("open-loop piezo (Bouc–Wen)", fontsize=9)
        a.tick_params(labelsize=7)
        a.legend(fontsize=7)
        for r in range(1, len(runs)):
            axs[r, 3].axis("off")
    fig.suptitle("closed-loop hysteresis of the sine test (loop width over the output range)",
                 fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.08, top=0.9, wspace=0.42,
                        hspace=0.55)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def _staircase(out: BenchOutcome, path: Path) -> Path | None:
    if not out.resolution:
        return None
    plt = _plt()
    fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    scale = (NANO_SCALE, NANO_SCALE, NANO_SCALE)
    units = ("Z [nm]", "θx [nrad]", "θy [nrad]")
    first = next(iter(out.resolution.values()))
    for key, run in out.resolution.items():
        for i in range(3):
            axs[i].plot(run.t, run.q_meas[:, i] * scale[i], lw=0.4, color=_COLOR.get(key),
                        alpha=0.7, label=f"{key}: {run.resolution_measured[i] * scale[i]:.0f}")
    for i in range(3):
        axs[i].plot(first.t, first.ref[:, i] * scale[i], "k-", lw=1.0, label="reference")
        axs[i].set_ylabel(units[i])
        axs[i].legend(fontsize=7, ncol=4)
    axs[0].set_title("staircase (resolution = 2 x 3σ of the measured pose)")
    axs[-1].set_xlabel("t [s]")
    return _save(fig, path)


def _sysid(out: BenchOutcome, path: Path) -> Path | None:
    s = out.sysid
    if s is None:
        return None
    plt = _plt()
    paper = paper_results()["system_identification"]["transfer_functions"]
    fig, axs = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
    # about 600 log-spaced points are plenty on log axes (the FRF has thousands)
    keep = np.unique(np.round(np.geomspace(1, s.f.size, 600)).astype(int) - 1)
    f = s.f[keep]
    sj = 2j * np.pi * f
    for i, ax in enumerate(AXES):
        h, fit = s.frf[i, i][keep], s.fit_response(i)[keep]
        tf = paper[ax]
        hp = tf["num"][0] / (sj * sj + tf["den"][1] * sj + tf["den"][2])
        axs[0, i].loglog(f, np.abs(h), ".", ms=1.5, color="0.5", label="FRF (measured)")
        axs[0, i].loglog(f, np.abs(fit), "-", color="tab:blue", lw=1.2, label="fit")
        axs[0, i].loglog(f, np.abs(hp), "--", color="tab:red", lw=1.0, label="paper TF")
        axs[1, i].semilogx(f, np.degrees(np.unwrap(np.angle(h))), ".", ms=1.5, color="0.5")
        axs[1, i].semilogx(f, np.degrees(np.angle(fit)), "-", color="tab:blue", lw=1.2)
        axs[1, i].semilogx(f, np.degrees(np.angle(hp)), "--", color="tab:red", lw=1.0)
        axs[0, i].set_title(f"{AXIS_NAMES[ax]}: f_n {s.resonance_hz[i]:.1f} Hz, fit/paper gain "
                            f"{abs(s.fit_response(i)[0]) / abs(hp[0]):.3f}", fontsize=9)
        axs[0, i].set_ylabel("|H| [" + ("µm" if i == 0 else "µrad") + " / effort unit]")
        axs[1, i].set_ylabel("phase [deg]")
        axs[1, i].set_xlabel("frequency [Hz]")
    axs[0, 0].legend(fontsize=7)
    ratio = s.expected_gain_ratio
    fig.text(0.5, 0.005, (f"The paper's TF (dashed) sits above the fit by the piezo's small-"
                          f"signal gain: a {s.amplitude_v:g} V chirp sees the Bouc-Wen "
                          f"element's slope (1 − α)/ρ = {ratio:.3f} of the large-signal gain the "
                          "TFs are scaled to (docs/benchmark.md)." if ratio < 0.999 else
                          "Hysteresis off: the fit and the paper's TF share the same gain.")
             + " Effort unit: the TFs' input; one unit moves the stage statically by the "
             "TF's DC gain (docs/env.md).", ha="center", va="bottom", fontsize=7.5, wrap=True)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.16, top=0.92, wspace=0.38, hspace=0.32)
    fig.savefig(path, dpi=_DPI)
    _plt().close(fig)
    return path


def write_figures(out: BenchOutcome, out_dir: str | Path) -> list[Path]:
    """Write the benchmark figures under ``out_dir`` and return their paths.

    Files: ``trajectories.png`` (3D and projections, reference vs SMC-NDO),
    ``errors_<ref>.png`` (per-axis error of each controller, scaled to the
    scored window), ``hysteresis.png`` (per controller and axis, measured
    minus reference against the reference; and the open-loop piezo loop),
    ``staircase.png`` and ``sysid.png`` (FRF, fit and the paper's TF).
    """
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    paths = [_trajectories(out, d / "trajectories.png")]
    paths += [_errors(out, name, d / f"errors_{_safe(name)}.png")
              for name, runs in out.tracking.items() if runs]
    paths += [_hysteresis(out, d / "hysteresis.png"), _staircase(out, d / "staircase.png"),
              _sysid(out, d / "sysid.png")]
    return [p for p in paths if p is not None]
