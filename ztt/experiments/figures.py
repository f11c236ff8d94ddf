"""PNG figures of a benchmark run, laid out like the paper's (needs matplotlib, ``plot`` extra)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ztt_env.metrics import DISPLAY_SCALE, NANO_SCALE
from ztt_env.paper import AXES, paper_results
from ztt_env.traces import decimate

if TYPE_CHECKING:
    from ztt.experiments.bench import BenchOutcome

__all__ = ["write_figures"]

_LABEL = {"Z": "Z [µm]", "theta_x": "θx [µrad]", "theta_y": "θy [µrad]"}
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
    refs = [name for name, runs in out.tracking.items() if runs]
    if not refs:
        return None
    fig = plt.figure(figsize=(13, 3.2 * len(refs)))
    for r, name in enumerate(refs):
        runs = out.tracking[name]
        key = "SMC-NDO" if "SMC-NDO" in runs else next(iter(runs))
        run = runs[key]
        thin = decimate(run.ref.shape[0], _MAX_3D_POINTS)
        ref, q = run.ref[thin] * DISPLAY_SCALE, run.q_meas[thin] * DISPLAY_SCALE
        ax = fig.add_subplot(len(refs), 4, 4 * r + 1, projection="3d")
        ax.plot(ref[:, 1], ref[:, 2], ref[:, 0], "k-", lw=0.8, label="reference")
        ax.plot(q[:, 1], q[:, 2], q[:, 0], "-", color=_COLOR.get(key, "tab:blue"), lw=0.6,
                label=key)
        ax.set_xlabel("θx [µrad]")
        ax.set_ylabel("θy [µrad]")
        ax.set_zlabel("Z [µm]")
        ax.set_title(name)
        for c, (i, j) in enumerate([(1, 2), (1, 0), (2, 0)]):
            a = fig.add_subplot(len(refs), 4, 4 * r + 2 + c)
            a.plot(ref[:, i], ref[:, j], "k-", lw=0.8)
            a.plot(q[:, i], q[:, j], "-", color=_COLOR.get(key, "tab:blue"), lw=0.6)
            a.set_xlabel(_LABEL[AXES[i]])
            a.set_ylabel(_LABEL[AXES[j]])
        if r == 0:
            ax.legend(loc="upper left", fontsize=7)
    return _save(fig, path)


def _errors(out: BenchOutcome, name: str, path: Path) -> Path:
    plt = _plt()
    fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for key, run in out.tracking[name].items():
        for i in range(3):
            axs[i].plot(run.t, run.err_meas[:, i] * DISPLAY_SCALE, lw=0.6, color=_COLOR.get(key),
                        label=key)
    for i, ax in enumerate(AXES):
        axs[i].set_ylabel("error " + _LABEL[ax])
        axs[i].grid(alpha=0.3)
    axs[0].legend(fontsize=8, ncol=3)
    axs[0].set_title(f"{name}: measured-pose tracking error")
    axs[-1].set_xlabel("time [s]")
    return _save(fig, path)


def _hysteresis(out: BenchOutcome, path: Path) -> Path | None:
    if not out.hysteresis:
        return None
    plt = _plt()
    n_col = 4 if out.open_loop else 3
    fig, axs = plt.subplots(1, n_col, figsize=(4 * n_col, 3.6))
    for key, run in out.hysteresis.items():
        for i in range(3):
            axs[i].plot(run.ref[:, i] * DISPLAY_SCALE, run.q_meas[:, i] * DISPLAY_SCALE, lw=0.7,
                        color=_COLOR.get(key), label=f"{key} {run.pct_measured[i]:.3f} %")
    for i, ax in enumerate(AXES):
        axs[i].set_xlabel("reference " + _LABEL[ax])
        axs[i].set_ylabel("measured " + _LABEL[ax])
        axs[i].legend(fontsize=7)
        axs[i].set_title(f"closed loop, {ax}")
    if out.open_loop:
        for label, (v, d) in out.open_loop.curves.items():
            width = out.open_loop.width_pct[label]
            axs[3].plot(v, d * DISPLAY_SCALE, lw=0.8, label=f"{label}: {width:.1f} %")
        axs[3].set_xlabel("voltage [V]")
        axs[3].set_ylabel("stroke, actuator 1 [µm]")
        axs[3].set_title("open-loop piezo (Bouc–Wen)")
        axs[3].legend(fontsize=7)
    return _save(fig, path)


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
    axs[-1].set_xlabel("time [s]")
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
        axs[0, i].set_title(f"{ax}: f_n {s.resonance_hz[i]:.1f} Hz")
        axs[0, i].set_ylabel("|H| [" + ("µm" if i == 0 else "µrad") + " / effort unit]")
        axs[1, i].set_ylabel("phase [deg]")
        axs[1, i].set_xlabel("frequency [Hz]")
    axs[0, 0].legend(fontsize=7)
    return _save(fig, path)


def write_figures(out: BenchOutcome, out_dir: str | Path) -> list[Path]:
    """Write the benchmark figures under ``out_dir`` and return their paths.

    Files: ``trajectories.png`` (3D and projections, reference vs SMC-NDO),
    ``errors_<ref>.png`` (per-axis error of each controller),
    ``hysteresis.png`` (closed-loop loops and the open-loop piezo loop),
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
