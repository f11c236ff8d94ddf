"""Text and Markdown tables of a benchmark result (``benchmark.json`` content)."""

from __future__ import annotations

from typing import Any

from ztt.experiments.acceptance import CHECK_KINDS
from ztt_env.paper import AXES, AXIS_NAMES

__all__ = ["text_report", "markdown_report", "number_text"]



def number_text(x: float | None, width: int = 0) -> str:
    """Return ``x`` as the report prints it: 4 decimals below 1, 3 below 10, 2, then 1."""
    if x is None:
        return f"{'-':>{width}s}"
    a = abs(x)
    s = f"{x:.4f}" if a < 1 else f"{x:.3f}" if a < 10 else f"{x:.2f}" if a < 100 else f"{x:.1f}"
    return f"{s:>{width}s}"


_Section = tuple[str, list[str], list[list[str]], list[str]]


def _sysid_section(s: dict[str, Any]) -> _Section:
    """Return the system identification's section of a report."""
    rows = []
    for ax in AXES:
        r, tf = s["resonance_hz"][ax], s["tf"][ax]
        rows.append([AXIS_NAMES[ax], f"{r['sim']:.2f}", f"{r['paper']:.1f}",
                     f"{tf['sim']['num'][0]:.4g}", f"{tf['paper']['num'][0]:.4g}",
                     f"{tf['sim']['den'][1]:.2f}", f"{tf['paper']['den'][1]:.2f}",
                     f"{tf['sim']['den'][2]:.4g}", f"{tf['paper']['den'][2]:.4g}"])
    return ("System identification (chirp 1-250 Hz, measured pose)",
            ["axis", "f_n sim", "paper", "b0 sim", "paper", "a1 sim", "paper",
             "a0 sim", "paper"], rows,
            ["TF = b0 / (s^2 + a1 s + a0); f_n = sqrt(a0)/2pi [Hz]",
             "b0 sim/paper " + " ".join(f"{s['numerator_ratio'][ax]:.3f}"
                                        for ax in AXES)
             + f"; predicted (1-alpha)/rho {s['expected_small_signal_gain_ratio']:.3f}"]
            + ([("large-signal gain/paper (full-range cycle) "
                 + " ".join(f"{v:.3f}" for v in s["large_signal_gain_ratio"].values()))]
               if all(v is not None
                      for v in s.get("large_signal_gain_ratio", {None: None}).values())
               else [])
            + ([f"! a probe left its range on {s['probe_out_count']} samples"]
               if s.get("probe_out_count") else []))


def _tracking_sections(d: dict[str, Any]) -> list[_Section]:
    """Return the tracking sections of a report (Table 3, agents, max error, improvement)."""
    out = []
    rows = []
    for ref, per in d["tracking"].items():
        for k, v in per.items():
            row = [ref[:10], k]
            for ax in AXES:
                sim = v["rmse_measured"][ax]
                pap = v["paper_rmse"][ax] if v["paper_rmse"] else None
                row += [number_text(sim), number_text(pap), f"{sim / pap:.2f}" if pap else "-"]
            sp = v.get("spread", {}).get("rmse_measured")
            row.append(f"{max(100 * sp['sd'][ax] / sp['mean'][ax] for ax in AXES):.1f}"
                       if sp else "-")
            rows.append(row)
    head = ["ref", "ctrl"]
    for ax in AXES:
        head += [f"{AXIS_NAMES[ax]}", "paper", "x"]
    head.append("sd%")
    seeds = d.get("seeds") or [d.get("seed")]
    notes = ["sim RMSE of the measured pose, Z [um], θx θy [urad]; x = sim / paper",
             f"mean of {len(seeds)} noise seeds ({seeds[0]}..{seeds[-1]}); sd% = row's "
             "largest sd over seeds, % of mean"]
    if float(d.get("speed", 1.0)) != 1.0:
        notes.append(f"speed x{d['speed']:g}: the paper's values are at x1 (not comparable)")
    for key, row in d.get("row_summary", {}).items():
        notes.append(f"{key}: {row['within_1.25x']}/{row['cells']} cells within x1.25, "
                     f"{row['within_2x']}/{row['cells']} within x2 ({row['role']})")
    cal = d.get("calibration", {})
    fitted = [r for r, i in d.get("references", {}).items() if i.get("source") == "calibrated"]
    if cal.get("applies", True) and fitted:
        notes.append("spiral: only its duration is fitted (amplitudes the paper's)")
    else:
        notes.append("no row is fitted: " + cal.get("applies_reason", "no calibrated "
                                                     "reference"))
    for ref, per in d["tracking"].items():
        for k, v in per.items():
            bad = [f"{n} {what}" for what, n in (("saturated", v["saturation_count"]),
                                                ("probe out", v["probe_out_count"])) if n]
            if v.get("diverged"):
                bad.append("DIVERGED")
            if bad:
                notes.append(f"! {ref} {k}: " + ", ".join(bad) + " (samples)")
    if d.get("quick"):
        notes.append("QUICK run: shortened references, not comparable with the paper")
    out.append(("Tracking (Table 3)", head, rows, notes))
    if d.get("tracking_agents"):
        out.append(_agent_section(d))
    pm = [(ref, v["SMC-NDO"]) for ref, v in d["tracking"].items()
          if "paper_max_error" in v.get("SMC-NDO", {})]
    if pm:
        rows = [[ref[:10]] + [f"{c['max_error'][ax]:.4f} / {c['paper_max_error'][ax]:.3f}"
                              for ax in AXES] for ref, c in pm]
        out.append(("SMC-NDO max |error| (sim / paper), Z [um], θ [urad]",
                    ["ref", "Z", "θx", "θy"], rows, []))
    imp = d.get("improvement_pct", {})
    if imp:
        rows = [[ref[:10]] + [f"{v[ax]['sim']:.1f} / "
                         + (f"{v[ax]['paper']:.1f}" if v[ax]["paper"] is not None else "-")
                         for ax in AXES] for ref, v in imp.items()]
        out.append(("Improvement SMC-NDO vs PID [%] (sim / paper)",
                    ["ref", "Z", "θx", "θy"], rows, []))
    return out


def _sections(d: dict[str, Any]) -> list[tuple[str, list[str], list[list[str]], list[str]]]:
    """Return (title, header, rows, notes) per section; shared by both formats."""
    out = []
    if "sysid" in d:
        out.append(_sysid_section(d["sysid"]))
    if "resolution" in d:
        rows = [[k] + [f"{v[ax]:.1f}" for ax in AXES] for k, v in d["resolution"].items()]
        p = d["resolution_paper"]
        rows.append(["paper SMC-NDO"] + [f"{p[ax]:.0f}" for ax in AXES])
        out.append(("Resolution (staircase, 2 x 3 sigma of the measured pose)",
                    ["controller", "Z [nm]", "θx [nrad]", "θy [nrad]"], rows,
                    [f"steps: {d['resolution_step']['Z']} nm, {d['resolution_step']['theta_x']}"
                     " nrad"]))
    if "tracking" in d:
        out += _tracking_sections(d)
    if "hysteresis_pct" in d:
        rows = []
        for k, v in d["hysteresis_pct"].items():
            rows.append([k] + [f"{v[ax]['sim']:.3f} / "
                               + (f"{v[ax]['paper']:.2f}" if v[ax]["paper"] is not None else "-")
                               for ax in AXES])
        ol = d.get("hysteresis_open_loop_pct", {})
        test = d.get("hysteresis_test", {})
        notes = [f"sine {test.get('frequency_hz', 0):.4g} Hz, {test.get('n_cycles')} cycles "
                 f"({test.get('frequency_source')})", "PID row fitted by the frequency, "
                 "SMC and SMC-NDO predicted"]
        if ol:
            notes.append("open-loop piezo loop width: "
                         + ", ".join(f"{k} {w:.1f} %" for k, w in ol.items()))
        out.append(("Closed-loop hysteresis [%] (sim / paper)", ["controller", "Z", "θx", "θy"],
                    rows, notes))
    return out


def _agent_section(d: dict[str, Any]) -> tuple[str, list[str], list[list[str]], list[str]]:
    """Return the ``--agent`` rows beside their base controller (not Table 3 rows)."""
    rows = []
    for ref, per in d["tracking_agents"].items():
        for label, v in per.items():
            base = v["base"]
            bcell = d["tracking"].get(ref, {}).get(base["row"], {}) \
                if base["source"] == "the bench row" else base
            row = [ref[:10], label, base["row"]]
            for ax in AXES:
                row += [number_text(v["rmse_true"][ax]), f"{v['vs_base']['rmse_true'][ax]:.3f}"]
            row.append(" ".join(f"{v['vs_base']['rmse_measured'][ax]:.3f}" for ax in AXES))
            row.append(f"{v['saturation_count']}/{bcell.get('saturation_count', '-')}")
            rows.append(row)
    head = ["ref", "agent", "base"]
    for ax in AXES:
        head += [f"{AXIS_NAMES[ax]} true", "/base"]
    head += ["meas /base (Z θx θy)", "sat"]
    notes = ["true-pose RMSE of the agent, Z [um], θx θy [urad]",
             "/base = agent / its base controller on the same references, speed and noise "
             "seeds (below 1: better)",
             "sat = saturated samples, agent/base, summed over seeds",
             "not Table 3 rows: no paper value, not in the acceptance checks or the "
             "per-row counts"]
    for ref, per in d["tracking_agents"].items():
        for label, v in per.items():
            if v["base"]["source"] != "the bench row":
                notes.append(f"{ref} {label}: base {v['base']['row']} {v['base']['source']}")
            if v.get("diverged"):
                notes.append(f"! {ref} {label}: DIVERGED")
    return ("Residual agents beside their base controller", head, rows, notes)


def _acceptance_lines(d: dict[str, Any]) -> list[str]:
    acc = d.get("acceptance", {})
    checks = list(acc.get("checks", {}).values())
    lines = []
    for kind, title in CHECK_KINDS.items():
        mine = [v for v in checks if v.get("kind", "claim") == kind]
        if mine:
            lines.append(f"{title}:")
            lines += [f"{'PASS' if v['pass'] else 'FAIL'}  {v['text']}" for v in mine]
    lines += [f"info  {x}" for x in acc.get("info", [])]
    lines += [f"note  {x}" for x in acc.get("notes", [])]
    return lines


def _acceptance_title(d: dict[str, Any]) -> str:
    return d.get("acceptance", {}).get("title", "Against the paper")


def text_report(d: dict[str, Any]) -> str:
    """Return the benchmark as plain-text tables (fits an 80-column terminal)."""
    cal = d.get("calibration", {}).get("id")
    lines = [f"ztt {d.get('version', '')}  seed {d.get('seed')}"
             + (f"  calibration {cal}" if cal else "")
             + ("  (QUICK)" if d.get("quick") else "")
             + ("" if d.get("complete", True) else "  (INCOMPLETE: interrupted)")]
    for title, head, rows, notes in _sections(d):
        widths = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]
        lines += ["", title]
        lines.append(" ".join(f"{h:>{w}s}" for h, w in zip(head, widths, strict=True)))
        lines += [" ".join(f"{c:>{w}s}" for c, w in zip(r, widths, strict=True)) for r in rows]
        lines += [f"  {n}" for n in notes]
    acc = _acceptance_lines(d)
    if acc:
        lines += ["", _acceptance_title(d)] + [f"  {a}" for a in acc]
    return "\n".join(lines)


def markdown_report(d: dict[str, Any]) -> str:
    """Return the benchmark as a Markdown document (``benchmark.md``)."""
    lines = ["# ztt bench", "",
             f"version {d.get('version')}, seed {d.get('seed')}, plant {d.get('plant')}, "
             f"calibration `{d.get('calibration', {}).get('id')}`"
             + (", **quick run** (not comparable with the paper)" if d.get("quick") else "")
             + ("" if d.get("complete", True) else ", **interrupted**"), ""]
    for title, head, rows, notes in _sections(d):
        lines += [f"## {title}", "", "| " + " | ".join(head) + " |",
                  "|" + "|".join("---" for _ in head) + "|"]
        lines += ["| " + " | ".join(c.strip() for c in r) + " |" for r in rows]
        lines += [""] + [f"- {n}" for n in notes] + [""]
    acc = _acceptance_lines(d)
    if acc:
        lines += [f"## {_acceptance_title(d)}", ""] + [f"- {a}" for a in acc] + [""]
    return "\n".join(lines)
