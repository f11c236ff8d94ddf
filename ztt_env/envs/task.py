"""The tracking task (observation, reward, termination) over a batch of closed loops.

One :class:`StageTask` drives ``n`` plants with their base controllers through
:class:`ztt_env.loop.LoopBatch`; the single env is the task with ``n = 1`` and the
vector env the task with ``n = num_envs``, so both step identically.

References live in a *bank* of rows (views ``bank_pos``, ``bank_vel``,
``bank_acc``, shape (n_rows, T, 3), SI, of one sample-major array ``bank``
(3, T, n_rows, 3)) that the compiled step indexes by ``ref_idx`` (one row
per member). With ``reference="random"`` rows
``0 .. n-1`` belong to the members: a member's row is overwritten with a
fresh curve at each of its resets (memory ``n · T · 72`` bytes, 1.9 MB per
member for the default 2 s curve). A fixed reference is one shared row;
references given to ``reset(options=...)`` are further shared rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from ztt_env.envs.defaults import default_error_bound, default_residual_scale
from ztt_env.envs.layout import (
    CFG_ACTION_PENALTY,
    CFG_BOUND,
    CFG_DECIM,
    CFG_LOOKAHEAD,
    CFG_REWARD_TRUE,
    CFG_SCALE,
    CFG_WEIGHTS,
    E_COUNT,
    E_RETURN,
    E_SSE_MEAS,
    E_SSE_TRUE,
    FL_TERMINATED,
    FL_TRUNCATED,
    M_ROW,
    M_SAMPLE,
    N_EPISODE,
    N_OUT,
    O_REWARD,
    O_RMS_TRUE,
    ROW_LEN,
    ROW_START,
    obs_dim,
)
from ztt_env.envs.task_kernel import (
    EFFORT_SCALE,
    ERROR_SCALE,
    TERMINATION_PENALTY,
    VEL_SCALE,
    observe_into,
)
from ztt_env.loop import LoopBatch
from ztt_env.loop.codegen import specialise
from ztt_env.loop.registry import resolve_controller
from ztt_env.metrics import DISPLAY_SCALE, DISPLAY_UNITS
from ztt_env.params import DT_TOLERANCE, RandomizationSpec, StageParams
from ztt_env.plant.packing import pack_params
from ztt_env.plant.rng import seed_states
from ztt_env.protocol import SPLITS, random_references
from ztt_env.references import (
    REFERENCE_NAMES,
    Reference,
    from_array,
    load_reference,
)
from ztt_env.validation import check_choice, check_per_axis, fmt

__all__ = ["TaskConfig", "StageTask", "StepOutput", "RESET_OPTIONS", "ERROR_SCALE",
           "VEL_SCALE", "EFFORT_SCALE", "TERMINATION_PENALTY"]

#: Keys ``reset(options=...)`` accepts.
RESET_OPTIONS: tuple[str, ...] = ("reference", "plant_params")
#: The template of the compiled agent step (built for each base law by codegen.specialise).
_TASK_KERNEL = "ztt_env.envs.task_kernel"
# keys of reference_options fixed by the env itself
_RESERVED_REFERENCE_OPTIONS = {"seed": "drawn per episode from the split",
                               "dt": "the plant's dt",
                               "duration": "give episode_duration="}


@dataclass(frozen=True)
class TaskConfig:
    """Validated arguments of the env (see :class:`ztt_env.envs.ZTTStageEnv`).

    ``residual_scale`` and ``error_bound`` left ``None`` take the defaults of
    the base controller (:mod:`ztt_env.envs.defaults`); after construction
    they hold the values in use.
    """

    reference: Any = "random"
    reference_split: str = "train"
    reference_options: dict[str, Any] | Sequence[dict[str, Any]] | None = None
    base_controller: Any = "smc_ndo"
    residual_scale: Any = None
    control_decimation: int = 10
    episode_duration: float = 2.0
    plant_params: StageParams | str | Path | None = None
    randomize: RandomizationSpec | bool | None = None
    lookahead: tuple[int, int] = (5, 10)
    reward_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    action_penalty: float = 1e-3
    reward_pose: str = "true"
    error_bound: float | None = None
    base_name: str = field(default="", init=False)

    def __post_init__(self) -> None:
        if isinstance(self.plant_params, (str, Path)):  # a --plant file, e.g. a twin.json
            object.__setattr__(self, "plant_params", StageParams.from_file(self.plant_params))
        if self.plant_params is not None and not isinstance(self.plant_params, StageParams):
            raise ValueError(f"plant_params={self.plant_params!r} must be a StageParams or "
                             "the path of a --plant file")
        dt = self.params.dt
        ctrl = resolve_controller(self.base_controller, dt)  # raises on a bad one
        object.__setattr__(self, "base_name", ctrl.name)
        # the defaults are those of the base's law
        rs = default_residual_scale(ctrl) if self.residual_scale is None else self.residual_scale
        object.__setattr__(self, "residual_scale",
                           check_per_axis("residual_scale", rs, strictly_positive=False))
        if isinstance(self.control_decimation, bool) or not isinstance(
                self.control_decimation, (int, np.integer)) or not (
                1 <= int(self.control_decimation) <= 10000):
            raise ValueError(f"control_decimation={self.control_decimation!r} must be an "
                             "integer in [1, 10000]")
        if not (np.isfinite(self.episode_duration) and 0 < self.episode_duration <= 3600):
            raise ValueError(f"episode_duration={self.episode_duration!r} must be in (0, 3600] s")
        la = tuple(int(x) for x in self.lookahead)
        if len(la) != 2 or la[0] < 0 or la[1] < 1:
            raise ValueError(f"lookahead={self.lookahead!r} must be (n_samples >= 0, "
                             "spacing >= 1 agent steps)")
        object.__setattr__(self, "lookahead", la)
        w = np.asarray(self.reward_weights, dtype=float)
        if w.shape != (3,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(f"reward_weights={self.reward_weights!r} must be 3 finite "
                             "values >= 0, not all 0")
        object.__setattr__(self, "reward_weights", tuple(float(x) for x in w))
        if not (np.isfinite(self.action_penalty) and self.action_penalty >= 0):
            raise ValueError(f"action_penalty={self.action_penalty!r} must be >= 0")
        check_choice("reward_pose", self.reward_pose, ("true", "measured"))
        eb = default_error_bound(ctrl) if self.error_bound is None else self.error_bound
        if not (isinstance(eb, (int, float, np.floating)) and np.isfinite(eb) and eb > 0):
            raise ValueError(f"error_bound={self.error_bound!r} must be > 0 [m or rad], or None")
        object.__setattr__(self, "error_bound", float(eb))
        if isinstance(self.randomize, bool):  # a config file's spelling: the default spec
            object.__setattr__(self, "randomize", RandomizationSpec() if self.randomize
                               else None)
        if self.randomize is not None and not isinstance(self.randomize, RandomizationSpec):
            raise ValueError(f"randomize={self.randomize!r} must be a RandomizationSpec, "
                             "True (its defaults) or False / None (the nominal plant)")
        check_choice("reference_split", self.reference_split, SPLITS)
        opts = {} if self.reference_options is None else self.reference_options
        sets = [opts] if isinstance(opts, dict) else list(opts) if isinstance(
            opts, (list, tuple)) else None
        if not sets or not all(isinstance(o, dict) for o in sets):
            raise ValueError(f"reference_options={opts!r} must be a dict of options of "
                             "make_reference('random', ...), or a non-empty list of such "
                             "dicts (member i draws with item i mod its length)")
        for o in sets:
            for key, why in _RESERVED_REFERENCE_OPTIONS.items():
                if key in o:
                    raise ValueError(f"reference_options may not set {key!r} ({why})")
        object.__setattr__(self, "reference_options",
                           dict(opts) if isinstance(opts, dict) else tuple(dict(o) for o in sets))
        ref = self.reference
        if isinstance(ref, str) and ref == "random":
            pass
        elif isinstance(ref, Reference):
            if abs(ref.dt - dt) > DT_TOLERANCE:
                raise ValueError(f"reference dt={ref.dt!r} s differs from the plant's "
                                 f"dt={dt!r} s")
        elif isinstance(ref, (str, Path)):
            if ref not in REFERENCE_NAMES and not str(ref).lower().endswith(".csv"):
                raise ValueError(f"unknown reference {fmt(ref)}; allowed: "
                                 f"{', '.join(REFERENCE_NAMES)} or a path to a .csv file")
        elif not isinstance(ref, np.ndarray):
            raise ValueError(f"reference={ref!r} must be 'random', a name, a Reference, an "
                             "(n, 3) SI array or a CSV path")

    @property
    def params(self) -> StageParams:
        """The nominal plant parameters."""
        return StageParams() if self.plant_params is None else self.plant_params

    @classmethod
    def argument_names(cls) -> list[str]:
        """Return the keyword arguments the env takes (the init fields)."""
        return [f.name for f in fields(cls) if f.init]


class StepOutput(NamedTuple):
    """Results of :meth:`StageTask.advance`, arrays over the ``n`` members (fresh each call).

    Attributes
    ----------
    obs : numpy.ndarray of float32, shape (n, obs_dim)
        Observation after the step.
    reward : numpy.ndarray, shape (n,)
    terminated, truncated : numpy.ndarray of bool, shape (n,)
    err_rms : numpy.ndarray, shape (n, 6)
        RMS tracking error over the step's window, true (0:3) and measured
        (3:6) [m, rad].
    any_ended : bool
        Whether some member terminated or was truncated.
    """

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    err_rms: np.ndarray
    any_ended: bool


def resolve_reference(ref: Any, dt: float) -> Reference:
    """Turn a fixed-reference argument into a :class:`Reference` at the plant's ``dt``.

    Parameters
    ----------
    ref : str, pathlib.Path, Reference or numpy.ndarray
        A name of :data:`ztt_env.references.REFERENCE_NAMES`, a CSV path, a
        Reference (its ``dt`` must be ``dt``) or an (n, 3) SI array sampled at ``dt``.
    dt : float
        The plant's sample period [s].

    Raises
    ------
    ValueError
        On ``"random"``, a reference of another ``dt``, or anything else.
    """
    if isinstance(ref, Reference):
        if abs(ref.dt - dt) > DT_TOLERANCE:
            raise ValueError(f"reference dt={ref.dt!r} s differs from the plant's dt={dt!r} s")
        return ref
    if isinstance(ref, np.ndarray):
        return from_array(ref, dt=dt, dt_out=dt)
    if isinstance(ref, str) and ref == "random":
        raise ValueError("reference='random' is not a fixed reference; reset options take a "
                         "name, a Reference, an (n, 3) array or a CSV path")
    if isinstance(ref, str) and ref in REFERENCE_NAMES:
        return load_reference(ref, dt=dt)
    if isinstance(ref, (str, Path)) and not str(ref).lower().endswith(".csv"):
        fixed = [n for n in REFERENCE_NAMES if n != "random"]
        raise ValueError(f"unknown reference {fmt(ref)}; allowed: {', '.join(fixed)} "
                         "or a path to a .csv file")
    if isinstance(ref, (str, Path)):
        return load_reference(ref, dt_out=dt)
    raise ValueError(f"reference={ref!r} must be a name, a Reference, an (n, 3) SI array or "
                     "a CSV path")


def _options_key(options: dict[str, Any]) -> tuple:
    """Return ``reference_options`` in a hashable form (values: scalars or 1-D)."""
    return tuple(sorted((k, v if np.ndim(v) == 0 else tuple(np.ravel(v).tolist()))
                        for k, v in options.items()))


@lru_cache(maxsize=8)
def _probe_curve(split: str, duration: float, dt: float, options_key: tuple) -> Reference:
    """One curve of the configured kind: checks the options and gives the bank length.

    Cached, so that many envs of one configuration (a ``SyncVectorEnv``) build it once.
    """
    options = dict(options_key)
    return random_references(split, [SPLITS[split].start], duration=duration, dt=dt,
                             **options)[0]


class StageTask:
    """``n`` closed loops with a shared task definition.

    Parameters
    ----------
    config : TaskConfig
    n : int
        Number of plants.
    """

    def __init__(self, config: TaskConfig, n: int) -> None:
        self.cfg = config
        self.n = int(n)
        p = config.params
        self.params = p  # the nominal plant (``config.params`` builds a new one each time)
        # packing a plant costs milliseconds (three matrix exponentials): the nominal
        # one is packed once, plants given to reset(options=...) once per object
        self._packed_nominal = pack_params(p)
        #: Each member's plant in its current episode (a ``StageParams``).
        self.member_params: list[StageParams] = [p] * self.n
        self._packed: dict[int, tuple[StageParams, np.ndarray]] = {}
        self.dt = p.dt
        self.decim = int(config.control_decimation)
        self.controller = resolve_controller(config.base_controller, p.dt)
        self.has_ndo = self.controller.estimates_disturbance
        self.batch = LoopBatch([p] * self.n, [self.controller] * self.n,
                               np.zeros(self.n, dtype=np.uint64))
        self._members = self.batch.groups[0][1]  # every member: one law
        self._kernel: ModuleType | None = None
        self.scale = np.asarray(config.residual_scale)
        self.weights = np.asarray(config.reward_weights) / np.sum(config.reward_weights)
        self.random_ref = isinstance(config.reference, str) and config.reference == "random"
        self.split = SPLITS[config.reference_split]
        ro = config.reference_options
        #: The random curves' options of each member (member i: item i mod the length).
        self.ref_option_sets = [dict(ro or {})] if not isinstance(ro, tuple) else list(ro)
        # per member: bank row (0) and current plant sample (1), one array for the kernel
        self.member = np.zeros((2, self.n), dtype=np.int64)
        # bank row of each member's own random curve (-1: none allocated)
        self.own_row = np.full(self.n, -1, dtype=np.int64)
        if self.random_ref:
            probes = [_probe_curve(config.reference_split, config.episode_duration, p.dt,
                                   _options_key(o)) for o in self.ref_option_sets]
            if len({r.n_steps for r in probes}) != 1:
                raise ValueError("reference_options: every set must give curves of one length "
                                 f"(got {sorted({r.n_steps for r in probes})} samples; the "
                                 "lead-in and dwell must agree)")
            probe = probes[0]
            self._probe = probe  # placeholder of an own row (the curves' length)
            self.own_row[:] = np.arange(self.n)
            self.ref_idx[:] = self.own_row
            self._set_bank([probe] * self.n)
            self._row_ref = [None] * self.n
        else:
            self._fixed = resolve_reference(config.reference, p.dt)
            self._set_bank([self._fixed])
        n_la, spacing = config.lookahead
        self.la_offsets = (np.arange(1, n_la + 1) * spacing * self.decim).astype(np.int64)
        self.obs_dim = obs_dim(n_la)
        self.noise_seed = np.zeros(self.n, dtype=np.int64)  # ``simulate(seed=...)`` equivalent
        #: Each member's episode (slots ``E_*`` of :mod:`ztt_env.envs.layout`): the last
        #: clipped action and the sums over the agent steps on the reference proper.
        self.episode = np.zeros((self.n, N_EPISODE))
        self.ep_terminated = np.zeros(self.n, dtype=bool)
        # the step's settings (slots CFG_*), fixed from here on
        self.settings = np.zeros(CFG_LOOKAHEAD + n_la)
        self.settings[CFG_SCALE:CFG_SCALE + 3] = self.scale
        self.settings[CFG_WEIGHTS:CFG_WEIGHTS + 3] = self.weights
        self.settings[CFG_ACTION_PENALTY] = float(config.action_penalty)
        self.settings[CFG_BOUND] = float(config.error_bound)
        self.settings[CFG_DECIM] = self.decim
        self.settings[CFG_REWARD_TRUE] = float(config.reward_pose == "true")
        self.settings[CFG_LOOKAHEAD:] = self.la_offsets
        self._st = tuple(self.batch.st)  # the plant-state arrays (updated in place)

    @property
    def kernel(self) -> ModuleType:
        """The compiled agent step built for the base's law (``task_kernel``'s copy)."""
        if self._kernel is None:
            self._kernel = specialise(_TASK_KERNEL, self.controller.law)
        return self._kernel

    def __getstate__(self) -> dict[str, Any]:
        """Return the state to pickle: all but the kernel module (built again on use)."""
        return {**self.__dict__, "_kernel": None}

    # ------------------------------------------------- views of the kernel's arrays
    # (properties, not attributes: a view would come back as a copy from a pickle)
    @property
    def ref_idx(self) -> np.ndarray:
        """Each member's bank row, shape (n,), int64 (a view)."""
        return self.member[M_ROW]

    @property
    def k(self) -> np.ndarray:
        """Each member's current plant sample, shape (n,), int64 (a view)."""
        return self.member[M_SAMPLE]

    @property
    def bank_pos(self) -> np.ndarray:
        """Reference positions of the bank rows, (n_rows, T, 3) [m, rad] (a view)."""
        return self.bank[0].transpose(1, 0, 2)

    @property
    def bank_vel(self) -> np.ndarray:
        """Reference velocities, (n_rows, T, 3) [m/s, rad/s] (a view)."""
        return self.bank[1].transpose(1, 0, 2)

    @property
    def bank_acc(self) -> np.ndarray:
        """Reference accelerations, (n_rows, T, 3) [m/s², rad/s²] (a view)."""
        return self.bank[2].transpose(1, 0, 2)

    @property
    def bank_len(self) -> np.ndarray:
        """Length of each bank row [samples], (n_rows,) (a view)."""
        return self.bank_meta[ROW_LEN]

    @property
    def bank_start(self) -> np.ndarray:
        """Metric start of each bank row [samples], (n_rows,) (a view)."""
        return self.bank_meta[ROW_START]

    # ---------------------------------------------------------------- references
    def _draw_curve(self, rng: np.random.Generator, i: int = 0) -> Reference:
        """One ``random`` curve of member ``i``'s options, its seed drawn from ``rng``."""
        seed = self.split.start + int(rng.integers(0, len(self.split)))
        opts = self.ref_option_sets[i % len(self.ref_option_sets)]
        return random_references(self.cfg.reference_split, [seed],
                                 duration=self.cfg.episode_duration, dt=self.dt, **opts)[0]

    def _set_bank(self, sources: Sequence[Reference | int]) -> None:
        """Lay the bank out anew: one row per source, a Reference or a row of the current bank.

        A row keeps its :class:`Reference` object only for fixed and override
        references (shared, few); a member's random curve lives in the bank alone.
        """
        lens = [r.n_steps if isinstance(r, Reference) else int(self.bank_len[r])
                for r in sources]
        n_rows, t = len(sources), max(lens)
        old = None
        if hasattr(self, "bank"):
            old = (self.bank, self.bank_meta.copy(), list(self._row_ref), list(self._row_info))
        # positions, velocities, accelerations, sample-major: members that run in step
        # (the usual case) read neighbouring memory (row-major: 68 instead of 41 µs
        # per vector step of 256 envs at decimation 1)
        self.bank = np.zeros((3, t, n_rows, 3))
        self.bank_meta = np.zeros((2, n_rows), dtype=np.int64)  # lengths, metric starts
        self._row_ref: list[Reference | None] = [None] * n_rows
        self._row_info: list[tuple[str, dict]] = [("", {})] * n_rows
        for j, r in enumerate(sources):
            if isinstance(r, Reference):
                self._write_row(j, r, keep=True)
                continue
            assert old is not None
            m = int(old[1][0, r])
            self.bank[:, :m, j] = old[0][:, :m, r]
            self.bank[0, m:, j] = old[0][0, m - 1, r]
            self.bank_meta[:, j] = old[1][:, r]
            self._row_ref[j] = old[2][r]
            self._row_info[j] = old[3][r]

    def _write_row(self, j: int, r: Reference, keep: bool) -> None:
        """Write ``r`` into bank row ``j`` (held at its last sample beyond its end).

        ``keep``: hold on to the Reference object (else only its name and info).
        """
        m = r.n_steps
        self.bank[0, :m, j] = r.pos
        self.bank[0, m:, j] = r.pos[-1]
        self.bank[1, :m, j] = r.vel
        self.bank[1, m:, j] = 0.0
        self.bank[2, :m, j] = r.acc
        self.bank[2, m:, j] = 0.0
        self.bank_len[j] = m
        self.bank_start[j] = r.metric_start
        self._row_ref[j] = r if keep else None
        self._row_info[j] = (r.name, r.info)

    def layout_for_reset(self, overrides: Sequence[Reference | None]) -> list[int | None]:
        """Lay the bank out for a reset of every member; return each member's override row.

        ``overrides[i]`` is member ``i``'s reference for its next episode, or
        None for the configured one. Rows: the fixed reference (if any), an
        own row per member without an override (random references), then
        each distinct override once. The bank is laid out anew only if this
        layout differs from the current one.
        """
        distinct: list[Reference] = []
        for r in overrides:
            if r is not None and all(r is not d for d in distinct):
                distinct.append(r)
        sources: list[Reference | int] = []
        own = np.full(self.n, -1, dtype=np.int64)
        if not self.random_ref:
            sources.append(self._fixed)
        else:
            for i, r in enumerate(overrides):
                if r is None:
                    own[i] = len(sources)
                    sources.append(int(self.own_row[i]) if self.own_row[i] >= 0
                                   else self._probe)
        first = len(sources)
        sources += distinct
        same = len(sources) == len(self._row_ref) and all(
            (r == j) if isinstance(r, int) else (r is self._row_ref[j])
            for j, r in enumerate(sources))
        if not same:
            self._set_bank(sources)
        self.own_row = own
        return [None if r is None else first + next(j for j, d in enumerate(distinct) if d is r)
                for r in overrides]

    def reference(self, i: int) -> Reference:
        """Return the reference member ``i`` follows in its current episode (SI)."""
        j = int(self.ref_idx[i])
        if self._row_ref[j] is not None:
            return self._row_ref[j]
        m = int(self.bank_len[j])
        name, info = self._row_info[j]
        return Reference(name, self.dt, self.bank_pos[j, :m], self.bank_vel[j, :m],
                         self.bank_acc[j, :m], int(self.bank_start[j]), info)

    # ------------------------------------------------------------------- episode
    def _pack(self, p: StageParams) -> np.ndarray:
        """Packed parameters of ``p``, cached by object (StageParams is frozen)."""
        hit = self._packed.get(id(p))
        if hit is None or hit[0] is not p:
            if len(self._packed) > 256:
                self._packed.clear()
            hit = (p, pack_params(p))
            self._packed[id(p)] = hit
        return hit[1]

    def reset_one(self, i: int, rng: np.random.Generator, *, override_row: int | None = None,
                  plant_params: StageParams | None = None) -> None:
        """Start member ``i``'s next episode, drawing from its generator ``rng``.

        In this order: a fresh random curve (with ``reference="random"`` and
        no override), the plant (``plant_params`` as given, else the nominal
        one randomised when ``randomize`` is set), the sensor-noise seed.

        Parameters
        ----------
        i : int
            Member.
        rng : numpy.random.Generator
            The member's own stream.
        override_row : int, optional
            Bank row of a reference given to ``reset(options=...)``.
        plant_params : StageParams, optional
            Plant for this episode (no randomisation on top).
        """
        if override_row is not None:
            self.ref_idx[i] = override_row
        elif self.random_ref:
            curve = self._draw_curve(rng, i)
            if self.own_row[i] < 0:  # back from an override: give it a row again
                n_rows = len(self._row_ref)
                self._set_bank(list(range(n_rows)) + [self._probe])
                self.own_row[i] = n_rows
            self._write_row(int(self.own_row[i]), curve, keep=False)
            self.ref_idx[i] = self.own_row[i]
        else:
            self.ref_idx[i] = 0
        if plant_params is not None:
            packed = self._pack(plant_params)
            self.member_params[i] = plant_params
        elif self.cfg.randomize is not None:
            drawn = self.params.randomize(rng, self.cfg.randomize)
            packed = pack_params(drawn)
            self.member_params[i] = drawn
        else:
            packed = self._packed_nominal
            self.member_params[i] = self.params
        self.noise_seed[i] = int(rng.integers(0, 2**63 - 1))
        self.batch.reset_one(i, seed_state=seed_states([int(self.noise_seed[i])])[0],
                             packed_params=packed)
        self.k[i] = 0
        self.episode[i] = 0.0
        self.ep_terminated[i] = False

    def advance(self, action: np.ndarray) -> StepOutput:
        """Advance every member by one agent step with ``action`` in [-1, 1].

        One compiled call (:func:`ztt_env.envs.task_kernel.task_step`) runs the
        window and computes reward, flags, the window's RMS errors and the next
        observation, into arrays allocated afresh on each call (a caller may
        keep them without a copy).

        Parameters
        ----------
        action : numpy.ndarray of float64, shape (n, 3)

        Returns
        -------
        StepOutput

        Raises
        ------
        ValueError
            If ``action`` has a non-finite entry.
        """
        b = self.batch
        n = self.n
        obs = np.empty((n, self.obs_dim), dtype=np.float32)
        out = np.empty((n, N_OUT))
        flags = np.empty((n, 2), dtype=bool)
        code = self.kernel.task_step(self._members, b.pp, *self._st, b.cp, b.cs, b.acc,
                         self.bank, self.bank_meta, self.member, self.settings, self.episode,
                         action, obs, out, flags)
        if code >= 0:
            raise ValueError(f"action contains a non-finite value {float(action.flat[code])!r}; "
                             "actions must be finite, in [-1, 1]")
        ended = code == -2
        term = flags[:, FL_TERMINATED]
        if ended:
            self.ep_terminated |= term
        return StepOutput(obs, out[:, O_REWARD], term, flags[:, FL_TRUNCATED],
                          out[:, O_RMS_TRUE:], ended)

    def observe(self) -> np.ndarray:
        """Return the observation of every member, shape (n, obs_dim), float32."""
        out = np.empty((self.n, self.obs_dim), dtype=np.float32)
        st = self.batch.st
        observe_into(out, st.q_meas, st.vel, self.batch.cs, self.bank, self.bank_meta,
                     self.member, self.settings, self.episode)
        return out

    def episode_metrics(self, i: int) -> dict[str, Any]:
        """Metrics of member ``i``'s episode so far, over the reference proper.

        Returns
        -------
        dict
            ``rmse_true_um_urad`` and ``rmse_measured_um_urad``: per-axis RMSE
            [µm, µrad, µrad] (units in ``units``, :data:`ztt_env.metrics.DISPLAY_UNITS`),
            NaN when no sample of the path proper was reached; ``n_samples``
            (plant samples of the agent steps that began on the path proper),
            ``path_fraction`` (that over the path's ``n - 1 - metric_start``
            transitions, at most 1; 1 for an episode run to its end),
            ``terminated`` (ended by the safety
            bound or a probe), ``ended_early`` (terminated before the path
            proper began, so no RMSE) and ``return``.
        """
        ep = self.episode[i]
        c = float(ep[E_COUNT])
        sse = np.concatenate([ep[E_SSE_TRUE:E_SSE_TRUE + 3], ep[E_SSE_MEAS:E_SSE_MEAS + 3]])
        rmse = (np.sqrt(sse / c) * DISPLAY_SCALE if c > 0 else np.full(6, np.nan))
        j = int(self.ref_idx[i])
        n_path = int(self.bank_len[j] - 1 - self.bank_start[j])  # transitions on the path
        axes = tuple(DISPLAY_UNITS)
        term = bool(self.ep_terminated[i])
        return {
            "rmse_true_um_urad": dict(zip(axes, rmse[0:3].tolist(), strict=True)),
            "rmse_measured_um_urad": dict(zip(axes, rmse[3:6].tolist(), strict=True)),
            "units": dict(DISPLAY_UNITS),
            "n_samples": int(c),
            "path_fraction": min(1.0, c / n_path) if n_path > 0 else float(c > 0),
            "terminated": term,
            "ended_early": term and c == 0,
            "return": float(ep[E_RETURN]),
        }
