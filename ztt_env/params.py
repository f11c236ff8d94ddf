"""Typed, frozen parameters of the simulated ZΘxΘy stage.

Every number of the plant chain (``docs/model.md``)
lives in :class:`StageParams`. Defaults that come from the paper (transfer
functions, ``Jinv``, stroke, voltage range, sensor range, ADC bits, sample
rate) are read from the shipped ``paper_results.json``; the rest are the
documented choices of docs/model.md. All values are SI: metres, radians, seconds,
volts. Axis order is ``(Z, theta_x, theta_y)``; actuator order PEA 1, 2, 3.

:class:`RandomizationSpec` describes the ranges of domain randomisation and
:meth:`StageParams.randomize` draws a perturbed copy from a seeded generator.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ztt_env.paper import paper_results
from ztt_env.validation import check_int, check_keys, check_range

__all__ = ["StageParams", "RandomizationSpec", "NominalModel", "nominal_model", "DT_TOLERANCE",
           "DEFAULT_DT"]

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


def _paper_tf() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(num, den1, den2)`` of the paper's three TFs, each shape (3,)."""
    tfs = paper_results()["system_identification"]["transfer_functions"]
    axes = ("Z", "theta_x", "theta_y")
    num = np.array([tfs[a]["num"][0] for a in axes], dtype=float)
    den1 = np.array([tfs[a]["den"][1] for a in axes], dtype=float)
    den2 = np.array([tfs[a]["den"][2] for a in axes], dtype=float)
    return num, den1, den2


def _default_omega() -> Vec3:
    _, _, den2 = _paper_tf()
    return tuple(float(x) for x in np.sqrt(den2))  # type: ignore[return-value]


def _default_zeta() -> Vec3:
    _, den1, den2 = _paper_tf()
    return tuple(float(x) for x in den1 / (2.0 * np.sqrt(den2)))  # type: ignore[return-value]


def _default_dc_gain() -> Vec3:
    num, _, den2 = _paper_tf()
    # The TFs map effort units to µm (Z) or µrad (θ); 1e-6 converts to m / rad.
    return tuple(float(x) for x in num / den2 * 1e-6)  # type: ignore[return-value]


def _default_jinv() -> Mat3:
    rows = paper_results()["inverse_kinematics_Jinv"]["rows"]
    return tuple(tuple(float(x) for x in r) for r in rows)  # type: ignore[return-value]


def _default_stroke_per_volt() -> float:
    p = paper_results()["actuators"]
    v_lo, v_hi = p["voltage_range_V"]
    return p["stroke_um"] * 1e-6 / (v_hi - v_lo)


def _default_v_range() -> tuple[float, float]:
    v_lo, v_hi = paper_results()["actuators"]["voltage_range_V"]
    return float(v_lo), float(v_hi)


def _default_probe_range() -> float:
    return paper_results()["sensors"]["range_um"] * 1e-6


def _default_adc_bits() -> int:
    return int(paper_results()["sensors"]["adc_bits"])


#: Angular positions of the three probes [deg] (docs/model.md §2.6, chosen).
PROBE_ANGLES_DEG: Vec3 = (90.0, 210.0, 330.0)


def _probe_geometry(angles_deg: Vec3, radius: float) -> np.ndarray:
    """Return ``M`` (3, 3) with ``gap - gap0 = M @ (Z, θx, θy)`` (small angles).

    For probes at ``angles_deg`` [deg] on a circle of ``radius`` [m].
    """
    ang = np.deg2rad(np.asarray(angles_deg))
    return np.column_stack([np.ones(3), radius * np.sin(ang), -(radius * np.cos(ang))])


def _default_probe_radius() -> float:
    """Probe-circle radius [m] at which the paper's ± noise bands agree.

    With white noise of one σ on every gap, the reconstructed pose has
    ``std(Z) = σ·a`` and ``std(θ) = σ·b / R`` for probes on a circle of
    radius ``R`` (``a``, ``b`` from the unit-radius geometry). The ratio of the
    paper's ±Z band to its ±θ band (the abstract's ±4 nm against the mean of
    ±250 and ±230 nrad) therefore fixes ``R = (band_Z / band_θ)·(b / a)``,
    whatever σ and whatever multiple of σ the ± denotes. The original design's 15 mm
    gives θ bands 1.57× the paper's with any σ (with its σ = 2 nm: ±327
    nrad at 3σ, where Z is ±3.5 nm), though the page chose σ to reproduce
    both (docs/model.md, departures).
    """
    bands = paper_results()["staircase_resolution_test"]["resolution_plus_minus_in_abstract"]
    band_z = bands["Z_nm"] * 1e-9
    band_theta = 0.5 * (bands["theta_x_nrad"] + bands["theta_y_nrad"]) * 1e-9
    m_inv = np.linalg.inv(_probe_geometry(PROBE_ANGLES_DEG, 1.0))
    cov = m_inv @ m_inv.T
    a = math.sqrt(cov[0, 0])
    b = math.sqrt(0.5 * (cov[1, 1] + cov[2, 2]))
    return float(band_z / band_theta * b / a)


#: Two sample periods closer than this are the same one [s] (a plant's, a reference's and
#: a controller's ``dt`` must agree to it).
DT_TOLERANCE = 1e-15


def _default_dt() -> float:
    return 1.0 / paper_results()["sensors"]["sample_rate_hz"]


#: The sample period of the paper's stage [s]: one over its sensors' sample rate (10 kHz).
#: The default ``dt`` of every function that takes one.
DEFAULT_DT: float = _default_dt()


#: Chosen sign pattern of the actuator-space coupling matrix ``C`` (docs/model.md §2.4).
COUPLING_PATTERN: Mat3 = ((0.0, 1.0, -1.0), (-1.0, 0.0, 1.0), (1.0, -1.0, 0.0))


def _default_coupling() -> Mat3:
    return tuple(tuple(0.03 * x for x in r) for r in COUPLING_PATTERN)  # type: ignore[return-value]


@dataclass(frozen=True)
class StageParams:
    """All parameters of the simulated stage (SI units, immutable).

    Parameters
    ----------
    dt : float
        Sample period of the controller, ADC and plant step [s]. Default 1e-4
        (the paper's 10 kHz).
    omega : tuple of 3 float
        Undamped modal frequency per axis [rad/s]; default ``sqrt(den[2])`` of
        the paper's TFs (113.4, 173.3, 184.6 Hz).
    zeta : tuple of 3 float
        Modal damping ratio per axis [-]; default ``den[1] / (2 omega)``
        (0.041, 0.027, 0.033).
    dc_gain : tuple of 3 float
        Static gain ``G0`` from effort to pose per axis [m / effort unit for Z,
        rad / effort unit for θ]; default ``num / den[2]`` · 1e-6 (0.743 µm,
        0.488 µrad, 1.080 µrad per effort unit).
    jinv : 3x3 tuple of float
        Inverse kinematics: actuator displacement [m] = ``jinv @ (Z [m], θx
        [rad], θy [rad])``; default the paper's matrix.
    stroke_per_volt : float
        Piezo stroke per volt ``d_p`` [m/V]; default 0.9e-6 (90 µm at 100 V).
    v_bias : float
        Bias voltage at zero effort [V]; default 50 (mid-stroke).
    v_min, v_max : float
        Amplifier output range [V]; default 0 and 100.
    amp_lag_hz : float
        Cut-off of the optional first-order amplifier lag [Hz]; default 5000.
    bw_alpha : float
        Bouc–Wen α [-]; default 0.30.
    bw_beta, bw_gamma : float
        Bouc–Wen β and γ [1/V]; default 0.02 each.
    coupling : 3x3 tuple of float
        Off-diagonal actuator-space coupling ``C`` [-] (zero diagonal);
        ``J_true = inv(jinv) @ (I + C)``. Default entries ±0.03.
    probe_radius : float
        Radius of the probe circle under the platform [m]; default 0.02357,
        the radius at which the paper's ±4 nm and ±250/230 nrad noise bands
        agree (the original design chose 0.015; see docs/model.md, departures).
    probe_angles_deg : tuple of 3 float
        Angular positions of the three probes [deg]; default (90, 210, 330).
    gap0 : float
        Probe gap with the stage at its zero pose [m]; default 25e-6.
    probe_range : float
        Measuring range of each capacitive probe [m]; default 50e-6.
    noise_std : float
        Standard deviation of the white noise on each probe gap [m]; default 2e-9.
    adc_bits : int
        ADC resolution over the probe range [bits]; default 16.
    vel_cutoff_hz : float
        Cut-off of the first-order low-pass on the backward-difference velocity
        estimate [Hz]; default 500.
    hysteresis, cross_coupling, amplifier_clip, amplifier_lag, sensor_noise, \
quantization, probe_clip, velocity_filter : bool
        Switches for each stage of the chain (docs/model.md §2). All on by default
        except ``amplifier_lag``. With a stage off: no Bouc–Wen (ρ = 1, h = 0),
        ``C = 0``, no clip to ``[v_min, v_max]``, no lag, no noise, no ADC
        rounding, no clip to ``[0, probe_range]``, raw backward difference.

    Notes
    -----
    Use :meth:`ideal` for the linear plant and :meth:`replace` for a modified
    copy. Derived quantities (``G0``-scaled allocation, ``J_true``, ZOH
    matrices, probe geometry, ρ) are computed once when the parameters are
    packed for the compiled kernels (:func:`ztt_env.plant.pack_params`).
    """

    dt: float = field(default_factory=_default_dt)
    omega: Vec3 = field(default_factory=_default_omega)
    zeta: Vec3 = field(default_factory=_default_zeta)
    dc_gain: Vec3 = field(default_factory=_default_dc_gain)
    jinv: Mat3 = field(default_factory=_default_jinv)
    stroke_per_volt: float = field(default_factory=_default_stroke_per_volt)
    v_bias: float = 50.0
    v_min: float = field(default_factory=lambda: _default_v_range()[0])
    v_max: float = field(default_factory=lambda: _default_v_range()[1])
    amp_lag_hz: float = 5000.0
    bw_alpha: float = 0.30
    bw_beta: float = 0.02
    bw_gamma: float = 0.02
    coupling: Mat3 = field(default_factory=_default_coupling)
    probe_radius: float = field(default_factory=_default_probe_radius)
    probe_angles_deg: Vec3 = PROBE_ANGLES_DEG
    gap0: float = 25e-6
    probe_range: float = field(default_factory=_default_probe_range)
    noise_std: float = 2e-9
    adc_bits: int = field(default_factory=_default_adc_bits)
    vel_cutoff_hz: float = 500.0
    hysteresis: bool = True
    cross_coupling: bool = True
    amplifier_clip: bool = True
    amplifier_lag: bool = False
    sensor_noise: bool = True
    quantization: bool = True
    probe_clip: bool = True
    velocity_filter: bool = True

    def __post_init__(self) -> None:
        # Normalise array-like inputs to tuples so the object stays hashable.
        for name in ("omega", "zeta", "dc_gain", "probe_angles_deg"):
            arr = check_range(name, getattr(self, name))
            if arr.shape != (3,):
                raise ValueError(f"{name} must have shape (3,), got {arr.shape} ({arr!r})")
            object.__setattr__(self, name, tuple(float(x) for x in arr))
        for name in ("jinv", "coupling"):
            arr = check_range(name, getattr(self, name))
            if arr.shape != (3, 3):
                raise ValueError(f"{name} must have shape (3, 3), got {arr.shape}")
            object.__setattr__(self, name, tuple(tuple(float(x) for x in r) for r in arr))
        self._validate()

    def _validate(self) -> None:
        check_range("dt", self.dt, 0.0, 1e-2, lo_open=True)
        check_range("omega", self.omega, 0.0, 0.5 * math.pi / self.dt, lo_open=True,
                     hi_open=True)
        check_range("zeta", self.zeta, 0.0, 1.0, lo_open=True, hi_open=True)
        check_range("dc_gain", self.dc_gain, 0.0, math.inf, lo_open=True)
        jinv = np.asarray(self.jinv)
        cond = np.linalg.cond(jinv)
        if not cond < 1e8:
            raise ValueError(f"jinv={self.jinv!r} is singular or ill-conditioned (cond={cond:g})")
        check_range("stroke_per_volt", self.stroke_per_volt, 0.0, 1e-3, lo_open=True)
        if not (math.isfinite(self.v_min) and math.isfinite(self.v_max)
                and self.v_min < self.v_max):
            raise ValueError(f"v_min={self.v_min!r} must be finite and below "
                             f"v_max={self.v_max!r}")
        check_range("v_bias", self.v_bias, self.v_min, self.v_max, lo_open=True, hi_open=True)
        check_range("amp_lag_hz", self.amp_lag_hz, 0.0, math.inf, lo_open=True)
        check_range("bw_alpha", self.bw_alpha, 0.0, 1.0, hi_open=True)
        check_range("bw_beta", self.bw_beta, 0.0, 1.0)
        check_range("bw_gamma", self.bw_gamma, 0.0, 1.0)
        if self.bw_beta + self.bw_gamma <= 0.0 and self.bw_alpha > 0.0:
            raise ValueError(f"bw_beta + bw_gamma = {self.bw_beta + self.bw_gamma!r} must be "
                             "> 0 when bw_alpha > 0 (otherwise h grows without bound)")
        if abs(self.bw_gamma) > self.bw_beta + 1e-15:
            raise ValueError(f"bw_gamma={self.bw_gamma!r} must satisfy |gamma| <= beta="
                             f"{self.bw_beta!r} (bounded, dissipative Bouc-Wen loop)")
        c = np.asarray(self.coupling)
        if np.any(np.diag(c) != 0.0):
            raise ValueError(f"coupling diagonal {np.diag(c)!r} must be zero")
        check_range("coupling", c, -0.5, 0.5)
        check_range("probe_radius", self.probe_radius, 0.0, 1.0, lo_open=True)
        check_range("probe_range", self.probe_range, 0.0, 1e-2, lo_open=True)
        check_range("gap0", self.gap0, 0.0, self.probe_range, lo_open=True, hi_open=True)
        check_range("noise_std", self.noise_std, 0.0, 1e-6)
        check_int("adc_bits", self.adc_bits, 1, 32)
        check_range("vel_cutoff_hz", self.vel_cutoff_hz, 0.0, 0.5 / self.dt, lo_open=True)
        if np.linalg.cond(_probe_geometry(self.probe_angles_deg, 1.0)) > 1e6:
            raise ValueError(f"probe_angles_deg={self.probe_angles_deg!r} give a singular "
                             "probe geometry (the pose cannot be reconstructed)")
        for name in ("hysteresis", "cross_coupling", "amplifier_clip", "amplifier_lag",
                     "sensor_noise", "quantization", "probe_clip", "velocity_filter"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name}={getattr(self, name)!r} must be a bool")

    # ------------------------------------------------------------------ helpers
    def replace(self, **changes: Any) -> StageParams:
        """Return a copy with some fields changed (validated again).

        Raises
        ------
        ValueError
            On an unknown field name or an invalid value.
        """
        names = {f.name for f in dataclasses.fields(self)}
        check_keys(changes, names, "StageParams field(s)")
        return dataclasses.replace(self, **changes)

    @classmethod
    def ideal(cls, **changes: Any) -> StageParams:
        """Return the linear, noise-free plant: every nonlinear stage off.

        Hysteresis, coupling, amplifier clip, noise, quantisation and probe clip
        are off; the velocity filter is kept (pass ``velocity_filter=False``
        for the raw backward difference).
        """
        base = dict(hysteresis=False, cross_coupling=False, amplifier_clip=False,
                    amplifier_lag=False, sensor_noise=False, quantization=False,
                    probe_clip=False)
        base.update(changes)
        return cls().replace(**base)

    def to_dict(self) -> dict[str, Any]:
        """Return the parameters as a JSON-serialisable dictionary."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = [list(r) for r in v] if f.name in ("jinv", "coupling") else (
                list(v) if isinstance(v, tuple) else v)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StageParams:
        """Build parameters from a dictionary as written by :meth:`to_dict`.

        Missing keys take their defaults; unknown keys raise ``ValueError``.
        """
        return cls().replace(**dict(data))

    @classmethod
    def from_file(cls, path: str | Path) -> StageParams:
        """Read a ``--plant`` file: a JSON object of :meth:`to_dict` fields at the top level.

        Missing fields take their defaults (a ``ztt identify`` twin, ``twin.json``, has
        them all).

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        ValueError
            One line naming the file: not JSON, not an object, an unknown field or an
            invalid value.
        """
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"plant file {str(p)!r} does not exist")
        try:
            data = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"plant file {str(p)!r} is not valid JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError(f"plant file {str(p)!r} must hold a JSON object of StageParams "
                             "fields")
        try:
            return cls.from_dict(data)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"plant file {str(p)!r}: {exc}") from None

    @property
    def adc_lsb(self) -> float:
        """ADC quantisation step on a probe gap [m] (range / 2**bits)."""
        return self.probe_range / float(2 ** int(self.adc_bits))

    @property
    def probe_xy(self) -> np.ndarray:
        """Probe positions in the platform plane [m], shape (3, 2) (x, y)."""
        ang = np.deg2rad(np.asarray(self.probe_angles_deg))
        return self.probe_radius * np.column_stack([np.cos(ang), np.sin(ang)])

    @property
    def probe_geometry(self) -> np.ndarray:
        """Matrix ``M`` (3, 3) with ``gap - gap0 = M @ (Z, θx, θy)`` (small angles)."""
        return _probe_geometry(self.probe_angles_deg, self.probe_radius)

    @property
    def j_true(self) -> np.ndarray:
        """True forward kinematics ``inv(jinv) @ (I + C)`` (3, 3), C = 0 if coupling off."""
        c = np.asarray(self.coupling) if self.cross_coupling else np.zeros((3, 3))
        return np.linalg.inv(np.asarray(self.jinv)) @ (np.eye(3) + c)

    def randomize(self, rng: np.random.Generator | int | None,
                  spec: RandomizationSpec | None = None) -> StageParams:
        """Return a perturbed copy drawn from ``spec`` with the generator ``rng``.

        Parameters
        ----------
        rng : numpy.random.Generator or int or None
            Source of randomness (an int seeds a new ``default_rng``).
        spec : RandomizationSpec, optional
            Ranges to draw from; default :class:`RandomizationSpec()`.

        Returns
        -------
        StageParams
            A new, validated parameter object; ``self`` is unchanged.
        """
        spec = RandomizationSpec() if spec is None else spec
        if not isinstance(spec, RandomizationSpec):
            raise ValueError(f"spec={spec!r} must be a RandomizationSpec")
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

        def rel(values: tuple[float, ...], r: float) -> tuple[float, ...]:
            return tuple(float(v * (1.0 + gen.uniform(-r, r))) for v in values)

        omega = rel(self.omega, spec.omega_rel)
        zeta = rel(self.zeta, spec.zeta_rel)
        gain = rel(self.dc_gain, spec.gain_rel)
        a, b, g = rel((self.bw_alpha, self.bw_beta, self.bw_gamma), spec.bouc_wen_rel)
        g = min(g, b)  # keep |gamma| <= beta (bounded loop)
        c = np.asarray(self.coupling, dtype=float).copy()
        if spec.coupling_abs > 0.0:
            off = ~np.eye(3, dtype=bool)
            c[off] = gen.uniform(-spec.coupling_abs, spec.coupling_abs, size=6)
        lo, hi = spec.noise_scale
        noise = self.noise_std * float(np.exp(gen.uniform(np.log(lo), np.log(hi))))
        return self.replace(omega=omega, zeta=zeta, dc_gain=gain, bw_alpha=a, bw_beta=b,
                            bw_gamma=g, coupling=c, noise_std=noise)


@dataclass(frozen=True)
class RandomizationSpec:
    """Ranges of domain randomisation (docs/model.md §2, last paragraph).

    Parameters
    ----------
    omega_rel : float
        Relative half-range of the modal frequencies (uniform, ±). Default 0.1.
    zeta_rel : float
        Relative half-range of the damping ratios. Default 0.1.
    gain_rel : float
        Relative half-range of the static gains ``G0``. Default 0.1.
    bouc_wen_rel : float
        Relative half-range of α, β, γ. Default 0.1.
    coupling_abs : float
        Each off-diagonal coupling entry is drawn anew, uniform in
        ``±coupling_abs``; 0 keeps the nominal matrix. Default 0.05.
    noise_scale : tuple of 2 float
        Range of the factor on ``noise_std`` (log-uniform). Default (0.5, 2).
    """

    omega_rel: float = 0.1
    zeta_rel: float = 0.1
    gain_rel: float = 0.1
    bouc_wen_rel: float = 0.1
    coupling_abs: float = 0.05
    noise_scale: tuple[float, float] = (0.5, 2.0)

    def __post_init__(self) -> None:
        for name in ("omega_rel", "zeta_rel", "gain_rel", "bouc_wen_rel"):
            check_range(name, getattr(self, name), 0.0, 0.9)
        check_range("coupling_abs", self.coupling_abs, 0.0, 0.5)
        ns = check_range("noise_scale", self.noise_scale)
        if ns.shape != (2,) or not (0.0 < ns[0] <= ns[1]):
            raise ValueError(f"noise_scale={self.noise_scale!r} must be (lo, hi) with "
                             "0 < lo <= hi")
        object.__setattr__(self, "noise_scale", (float(ns[0]), float(ns[1])))

    @classmethod
    def none(cls) -> RandomizationSpec:
        """Return a spec that draws the nominal parameters (all ranges zero)."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, (1.0, 1.0))


@dataclass(frozen=True)
class NominalModel:
    """The controllers' nominal lumped model ``m q'' + c q' + k q = u`` per axis (SI).

    Attributes
    ----------
    m, c, k : numpy.ndarray
        Shape (3,). ``m = 1 / (num · 1e-6)`` [effort·s²/m or effort·s²/rad],
        ``c = den[1] m`` [effort·s/m], ``k = den[2] m`` [effort/m].
    """

    m: np.ndarray
    c: np.ndarray
    k: np.ndarray


def nominal_model() -> NominalModel:
    """Return the nominal model from the paper's identified transfer functions.

    This is what the controllers use; it never comes from a randomised plant.
    """
    num, den1, den2 = _paper_tf()
    m = 1.0 / (num * 1e-6)
    return NominalModel(m=m, c=den1 * m, k=den2 * m)
