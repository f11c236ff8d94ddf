"""``ztt identify``'s report: ``identify.md`` and three figures a reader takes in at a glance.

- ``frf.png``: per axis, the magnitude (top) and phase (bottom) of the response to each
  actuator, data (dots, the multisine's lines) and twin (lines, the same estimator on the
  twin's noise-free output), the coupling columns among them;
- ``hysteresis.png``: per axis over the hysteresis segment, what hysteresis adds to the
  pose against the pose the twin's static map gives without it (:func:`static_pose`),
  data and twin: the loops themselves;
- ``validation.png``: the validation segment (never fitted), data and twin per axis, and
  below it the residual.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ztt_env.files import write_text_atomic
from ztt_env.paper import AXES
from ztt_env.params import StageParams
from ztt_env.plant import allocation_matrix, stroke_rho
from ztt_env.twin.identify import Identification
from ztt_env.twin.linear import frf
from ztt_env.twin.records import Record, volts_to_effort

__all__ = ["write_report", "report_markdown", "plan_figure", "static_pose", "FIGURES"]

#: The figures :func:`write_report` draws.
FIGURES: tuple[str, ...] = ("frf.png", "hysteresis.png", "validation.png")
_LABEL = {"Z": "Z [µm]", "theta_x": "θx [µrad]", "theta_y": "θy [µrad]"}
#: How the report shows a parameter of ``identify.json`` (SI there): (scale, unit).
_SHOWN = {"omega": (1.0 / (2.0 * np.pi), "Hz"), "dc_gain_Z": (1e6, "µm / effort unit"),
          "dc_gain": (1e6, "µrad / effort unit"), "noise_std": (1e9, "nm")}


def _shown(name: str, unit: str) -> tuple[float, str]:
    """Return the display scale and unit of parameter ``name`` (SI ``unit``)."""
    for key in (name, name.rsplit("_", 1)[0], name.split("_")[0]):
        if key in _SHOWN:
            return _SHOWN[key]
    if name.startswith("dc_gain"):
        return _SHOWN["dc_gain"]
    return 1.0, unit


def _param_rows(doc: dict) -> list[str]:
    rows = ["| parameter | value | standard error | nominal | unit |", "|---|---:|---:|---:|---|"]
    for name, p in doc["parameters"].items():
        k, unit = _shown(name, p["unit"])
        rows.append(f"| {name} | {p['value'] * k:.6g} | {p['se'] * k:.3g} | "
                    f"{p['nominal'] * k:.6g} | {unit} |")
    return rows


def report_markdown(doc: dict, run_path: str, twin_path: str) -> str:
    """Return ``identify.md`` for ``identify.json``'s content ``doc``."""
    fp = doc["fit_percent"]
    lines = [f"# Twin of `{run_path}`", ""]
    if doc["warnings"]:
        lines += ["**Warnings: this twin may not stand for the stage.**", ""]
        lines += [f"- {w}" for w in doc["warnings"]] + [""]
    else:
        lines += ["No warning: the residuals are white, independent of the input, at the "
                  "sensor noise, and the validation segment fits.", ""]
    lines += [f"The twin is `{twin_path}` (a `--plant` file). Fit in "
              f"{doc['seconds']['identify']:.1f} s, {doc['iterations']} Levenberg–Marquardt "
              "iterations.", "", "## Fit per axis (normalised RMSE fit, %)", "",
              "| data | " + " | ".join(AXES) + " |", "|---|---:|---:|---:|"]
    for k in ("fitting", "validation"):
        lines.append(f"| {k} | " + " | ".join(f"{fp[k][a]:.3f}" for a in AXES) + " |")
    w, x = doc["whiteness"], doc["cross_correlation"]
    lines += ["", "## Residual tests", "",
              f"- whiteness (lags 1–{w['lags']}): largest normalised autocorrelation "
              f"{max(w['peak']):.2f} against {w['bound']:.2f}: "
              f"{'passed' if w['passed'] else 'FAILED'};",
              f"- independence from the input (lags 0–{x['lags']}): largest "
              f"{max(max(r) for r in x['peak']):.2f} against {x['bound']:.2f}: "
              f"{'passed' if x['passed'] else 'FAILED'};",
              f"- residual RMS over the sensor noise's: {doc['residual_over_noise']:.3f}.",
              "", "## Parameters", ""]
    lines += _param_rows(doc)
    if doc["at_bound"]:
        lines += ["", "On a bound of the fit: " + ", ".join(doc["at_bound"]) + "."]
    if doc["unidentified"]:
        lines += ["", "Not identified by the data: " + ", ".join(doc["unidentified"]) + "."]
    lines += ["", "Kept at their nominal values: " + ", ".join(doc["fixed"]) + ".", "",
              "![FRF](frf.png)", "", "![hysteresis](hysteresis.png)", "",
              "![validation](validation.png)", ""]
    return "\n".join(lines)


def _frf_figure(rec: Record, idf: Identification, path: Path) -> None:
    import matplotlib  # matplotlib is slow to import and needed by the figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fit = idf.fit
    dt = rec.dt
    data = frf(rec.volts, fit.data, fit.bounds["multisine"], dt)
    twin = frf(rec.volts, fit.model, fit.bounds["multisine"], dt)
    fig, axs = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    colors = ("tab:blue", "tab:orange", "tab:green")
    for i, ax_name in enumerate(AXES):
        for a in range(3):
            f = data.f[a]
            axs[0, i].loglog(f, np.abs(data.h[i, a]) * 1e6, ".", ms=2, color=colors[a],
                             alpha=0.5)
            axs[0, i].loglog(f, np.abs(twin.h[i, a]) * 1e6, "-", lw=1, color=colors[a],
                             label=f"from v{a + 1}")
            axs[1, i].semilogx(f, np.degrees(np.angle(data.h[i, a])), ".", ms=2,
                               color=colors[a], alpha=0.5)
            axs[1, i].semilogx(f, np.degrees(np.angle(twin.h[i, a])), "-", lw=1,
                               color=colors[a])
        axs[0, i].set_title(f"{ax_name}: dots data, lines twin")
        unit = "µm" if i == 0 else "µrad"
        axs[0, i].set_ylabel(f"|{_LABEL[ax_name].split()[0]}| per volt [{unit}/V]")
        axs[1, i].set_ylabel("phase [deg]")
        axs[1, i].set_xlabel("frequency [Hz]")
        axs[0, i].legend(fontsize=8)
    fig.suptitle("Frequency response from each actuator (multisine segment)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def static_pose(volts: np.ndarray, params: StageParams) -> np.ndarray:
    """Return the pose (n, 3) [m, rad] that ``volts`` (n, 3) would give without hysteresis.

    The plant's quasi-static chain with ``h = 0``: the amplifier's output
    ``v_bias + A A_nom⁻¹ (v - v_bias)``, the stroke ``d_p / ρ`` and ``J_true``.
    """
    v_act = volts_to_effort(volts, params) @ allocation_matrix(params).T
    return (params.stroke_per_volt / stroke_rho(params)) * v_act @ params.j_true.T


def _hysteresis_figure(rec: Record, idf: Identification, path: Path) -> None:
    import matplotlib  # matplotlib is slow to import and needed by the figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fit = idf.fit
    a, b = fit.bounds["hysteresis"]
    lin = static_pose(rec.volts[a:b], idf.twin)
    fig, axs = plt.subplots(1, 3, figsize=(13, 4))
    for i, ax_name in enumerate(AXES):
        unit = _LABEL[ax_name].split()[-1]
        axs[i].plot(lin[:, i] * 1e6, (fit.data[a:b, i] - lin[:, i]) * 1e6, ".", ms=1,
                    alpha=0.2, label="data")
        axs[i].plot(lin[:, i] * 1e6, (fit.model[a:b, i] - lin[:, i]) * 1e6, "-", lw=0.7,
                    color="k", label="twin")
        axs[i].set_xlabel(f"{ax_name} without hysteresis (the twin's static map) {unit}")
        axs[i].set_ylabel(f"{ax_name} − that {unit}")
        axs[i].set_title(f"{ax_name}: hysteresis loops")
        axs[i].legend(fontsize=8, markerscale=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _validation_figure(rec: Record, idf: Identification, path: Path) -> None:
    import matplotlib  # matplotlib is slow to import and needed by the figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fit = idf.fit
    a, b = fit.bounds["validation"]
    t = rec.t[a:b]
    fig, axs = plt.subplots(2, 3, figsize=(13, 5.5), sharex=True,
                            gridspec_kw={"height_ratios": [2, 1]})
    for i, ax_name in enumerate(AXES):
        axs[0, i].plot(t, fit.data[a:b, i] * 1e6, lw=0.6, label="data")
        axs[0, i].plot(t, fit.model[a:b, i] * 1e6, lw=0.6, ls="--", color="k", label="twin")
        pct = idf.fit_pct["validation"][ax_name]
        axs[0, i].set_title(f"{ax_name}: validation, fit {pct:.2f} %")
        axs[0, i].set_ylabel(_LABEL[ax_name])
        axs[0, i].legend(fontsize=8)
        res = (fit.data[a:b, i] - fit.model[a:b, i]) * 1e6
        axs[1, i].plot(t, res * (1e3 if i == 0 else 1.0), lw=0.4, color="tab:red")
        axs[1, i].set_ylabel("data − twin [nm]" if i == 0 else "data − twin [µrad]")
        axs[1, i].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(rec: Record, idf: Identification, doc: dict, out_dir: str | Path,
                 twin_path: str, figures: bool = True) -> list[Path]:
    """Write ``identify.md`` and (with ``figures``) :data:`FIGURES` into ``out_dir``."""
    out = Path(out_dir)
    paths = [write_text_atomic(out / "identify.md", report_markdown(doc, rec.path, twin_path))]
    if figures:
        for name, draw in zip(FIGURES, (_frf_figure, _hysteresis_figure, _validation_figure),
                              strict=True):
            tmp = out / f".{name}.tmp.png"
            draw(rec, idf, tmp)
            tmp.replace(out / name)
            paths.append(out / name)
    return paths


def plan_figure(rmse: np.ndarray, chosen: int, name: str, path: Path) -> None:
    """Draw ``plan.png``: the twin's true-pose RMSE per trial and axis (log), the kept one marked.

    Parameters
    ----------
    rmse : numpy.ndarray, shape (trials + 1, 3)
        [µm, µrad]; row 0 is the base alone.
    chosen : int
        The trial kept.
    name : str
        The reference's name.
    path : Path
        The file.
    """
    import matplotlib  # matplotlib is slow to import and needed by the figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 3, figsize=(12, 3.6))
    trials = np.arange(rmse.shape[0])
    for i, ax_name in enumerate(AXES):
        axs[i].semilogy(trials, rmse[:, i], "o-", ms=3)
        axs[i].semilogy([chosen], [rmse[chosen, i]], "*", ms=12, color="tab:red",
                        label=f"kept: trial {chosen}")
        axs[i].set_xlabel("trial (0: the base alone)")
        axs[i].set_ylabel(f"true-pose RMSE {_LABEL[ax_name]}")
        axs[i].set_title(f"{ax_name}")
        axs[i].legend(fontsize=8)
    fig.suptitle(f"Plan for {name} in the noise-free twin")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
