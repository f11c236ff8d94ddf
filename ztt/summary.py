"""A plain-text summary of the stage model and a short open-loop run."""

from __future__ import annotations

import numpy as np

from ztt_env import StageParams
from ztt_env.paper import AXES
from ztt_env.plant import bouc_wen_span, simulate_open_loop

__all__ = ["plant_summary"]


def plant_summary(params: StageParams | None = None, seed: int = 0) -> str:
    """Return a multi-line summary of ``params`` and of a 0.2 s open-loop step.

    Parameters
    ----------
    params : StageParams, optional
        Default ``StageParams()``.
    seed : int
        Noise seed of the step run.
    """
    p = StageParams() if params is None else params
    lines = ["ZΘxΘy stage model (docs/model.md)", ""]
    lines.append(f"{'axis':8s} {'f_n [Hz]':>9s} {'zeta':>7s} {'G0':>16s}")
    units = ("um/unit", "urad/unit", "urad/unit")
    for ax, name in enumerate(AXES):
        lines.append(f"{name:8s} {p.omega[ax] / (2 * np.pi):9.1f} {p.zeta[ax]:7.4f} "
                     f"{p.dc_gain[ax] * 1e6:8.4f} {units[ax]}")
    rho = bouc_wen_span(p.bw_alpha, p.bw_beta, p.bw_gamma, p.v_min, p.v_max) / (
        p.v_max - p.v_min)
    minv = np.linalg.inv(p.probe_geometry)
    sig = p.noise_std * np.sqrt(np.sum(minv**2, axis=1))
    lines += [
        "",
        f"Bouc-Wen alpha={p.bw_alpha} beta={p.bw_beta} gamma={p.bw_gamma} 1/V, rho={rho:.4f}",
        f"amplifier {p.v_min:g}-{p.v_max:g} V, bias {p.v_bias:g} V, "
        f"{p.stroke_per_volt * 1e6:.2f} um/V",
        f"probes: R={p.probe_radius * 1e3:g} mm, range {p.probe_range * 1e6:g} um, "
        f"{p.adc_bits}-bit ADC (LSB {p.adc_lsb * 1e9:.3f} nm), noise {p.noise_std * 1e9:g} nm",
        f"pose noise floor: Z {sig[0] * 1e9:.2f} nm, theta_x {sig[1] * 1e9:.0f} nrad, "
        f"theta_y {sig[2] * 1e9:.0f} nrad (1 sigma)",
        f"dt = {p.dt * 1e6:g} us ({1 / p.dt:g} Hz); velocity filter {p.vel_cutoff_hz:g} Hz",
    ]
    n = int(round(0.2 / p.dt))
    u = np.tile([5.0, 5.0, 5.0], (n, 1))
    res = simulate_open_loop(u, p, seed=seed)
    q = res.q_true[0, -1]
    lines += ["", "open-loop step of 5 effort units on every axis, 0.2 s:"]
    for ax, name in enumerate(AXES):
        lines.append(f"  {name:8s} final {q[ax] * 1e6:9.4f} {'um' if ax == 0 else 'urad'} "
                     f"(linear G0*u = {p.dc_gain[ax] * 5e6:.4f}); peak "
                     f"{res.q_true[0, :, ax].max() * 1e6:.4f}")
    lines.append(f"  saturated samples: {int(res.saturated.sum())}, "
                 f"probe out of range: {int(res.probe_out.sum())}")
    return "\n".join(lines)
