"""The tracking task (observation, reward, termination) over a batch of closed loops.

One :class:`StageTask` drives ``n`` plants with their base controllers through
:class:`baselines.LoopBatch`; the single env is the task with ``n = 1`` and the
vector env the task with ``n = num_envs``, so both step identically.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines import Controller, LoopBatch, make_controller
from baselines import kernels as K
from ztt_env.envs.task_kernel import (
    EFFORT_SCALE,
    ERROR_SCALE,
    TERMINATION_PENALTY,
    VEL_SCALE,
    observe_into,
    task_step,
)
from ztt_env.params import RandomizationSpec, StageParams
from ztt_env.plant.packing import pack_params
from ztt_env.plant.rng import seed_states
from ztt_env.references import (
    REFERENCE_NAMES,
    Reference,
    from_array,
    load_reference,
    make_reference,
)

__all__ = ["TaskConfig", "StageTask", "ERROR_SCALE", "VEL_SCALE", "EFFORT_SCALE",
           "TERMINATION_PENALTY"]


@dataclass(frozen=True)
class TaskConfig:
    """Validated arguments of the env (see :class:`ztt_env.envs.ZTTStageEnv`)."""

    reference: Any = "random"
    base_controller: Any = "smc_ndo"
    residual_scale: tuple[float, float, float] = (0.5, 0.5, 0.5)
    control_decimation: int = 10
    episode_duration: float = 2.0
    plant_params: StageParams | None = None
    randomize: RandomizationSpec | None = None
    lookahead: tuple[int, int] = (5, 10)
    reward_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    action_penalty: float = 1e-3
    reward_pose: str = "true"
    error_bound: float = 5e-5
    n_ref_bank: int = 16

    def __post_init__(self) -> None:
        rs = np.asarray(self.residual_scale, dtype=float)
        if rs.ndim == 0:
            rs = np.repeat(rs, 3)
        if rs.shape != (3,) or not np.all(np.isfinite(rs)) or np.any(rs < 0):
            raise ValueError(f"residual_scale={self.residual_scale!r} must be 3 finite values "
                             ">= 0 (effort units per unit action)")
        object.__setattr__(self, "residual_scale", tuple(float(x) for x in rs))
        if not isinstance(self.control_decimation, (int, np.integer)) or not (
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
        if w.shape != (3,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"reward_weights={self.reward_weights!r} must be 3 finite "
                             "values >= 0")
        object.__setattr__(self, "reward_weights", tuple(float(x) for x in w))
        if not (np.isfinite(self.action_penalty) and self.action_penalty >= 0):
            raise ValueError(f"action_penalty={self.action_penalty!r} must be >= 0")
        if self.reward_pose not in ("true", "measured"):
            raise ValueError(f"reward_pose={self.reward_pose!r} must be 'true' or 'measured'")
        if not (np.isfinite(self.error_bound) and self.error_bound > 0):
            raise ValueError(f"error_bound={self.error_bound!r} must be > 0 [m or rad]")
        if self.plant_params is not None and not isinstance(self.plant_params, StageParams):
            raise ValueError(f"plant_params={self.plant_params!r} must be a StageParams")
        if self.randomize is not None and not isinstance(self.randomize, RandomizationSpec):
            raise ValueError(f"randomize={self.randomize!r} must be a RandomizationSpec")
        ctrl = self.base_controller
        if not isinstance(ctrl, Controller):
            make_controller(ctrl)  # raises on an unknown name
        ref = self.reference
        if isinstance(ref, str) and ref != "random" and ref in REFERENCE_NAMES:
            pass
        elif isinstance(ref, (str, Path)) and ref != "random":
            if isinstance(ref, str) and not ref.lower().endswith(".csv"):
                raise ValueError(f"unknown reference {ref!r}; allowed: "
                                 f"{sorted(REFERENCE_NAMES)}, or a path to a .csv file")

    @property
    def params(self) -> StageParams:
        """The nominal plant parameters."""
        return StageParams() if self.plant_params is None else self.plant_params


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
        self.dt = p.dt
        self.decim = int(config.control_decimation)
        ctrl = config.base_controller
        self.controller = ctrl if isinstance(ctrl, Controller) else make_controller(ctrl, dt=p.dt)
        self.has_ndo = self.controller.kind == K.KIND_SMC_NDO
        self.is_none = self.controller.kind == K.KIND_NONE
        self.batch = LoopBatch([p] * self.n, [self.controller] * self.n,
                               np.zeros(self.n, dtype=np.uint64))
        self.scale = np.asarray(config.residual_scale)
        self.weights = np.asarray(config.reward_weights) / np.maximum(
            np.sum(config.reward_weights), 1e-300)
        self.random_ref = isinstance(config.reference, str) and config.reference == "random"
        self.fixed_ref: Reference | None = None
        if not self.random_ref:
            r = config.reference
            if isinstance(r, Reference):
                self.fixed_ref = r
            elif isinstance(r, np.ndarray):
                self.fixed_ref = from_array(r, dt=p.dt, dt_out=p.dt)
            else:
                self.fixed_ref = load_reference(r, dt=p.dt) if isinstance(r, str) and \
                    r in REFERENCE_NAMES else load_reference(r, dt_out=p.dt)
            self._set_bank([self.fixed_ref])
        n_la, spacing = config.lookahead
        self.la_offsets = (np.arange(1, n_la + 1) * spacing * self.decim).astype(np.int64)
        self.obs_dim = 3 * (3 + (1 if self.has_ndo else 0) + n_la + 1)
        self.ref_idx = np.zeros(self.n, dtype=np.int64)
        self.k = np.zeros(self.n, dtype=np.int64)
        self.prev_action = np.zeros((self.n, 3))
        self.noise_seed = np.zeros(self.n, dtype=np.int64)  # ``simulate(seed=...)`` equivalent
        self.residual = np.zeros((self.n, 1, 3))
        self.ep_sse = np.zeros((self.n, 6))
        self.ep_count = np.zeros(self.n)
        self.ep_return = np.zeros(self.n)
        self._zero_start = np.zeros(self.n, dtype=np.int64)
        self._empty3 = np.zeros((self.n, 0, 3))
        self._empty2 = np.zeros((self.n, 0), dtype=np.int8)
        self._no_dist = np.zeros((self.n, 0, 3))
        # outputs of the last compiled step (advance() replaces them with fresh arrays)
        self._obs = np.zeros((self.n, self.obs_dim), dtype=np.float32)
        self._reward = np.zeros(self.n)
        self._term = np.zeros(self.n, dtype=bool)
        self._trunc = np.zeros(self.n, dtype=bool)
        self._err_rms = np.zeros((self.n, 6))
        self._reward_true = config.reward_pose == "true"
        self._cfg = np.concatenate([self.scale, self.weights,
                                    [float(config.action_penalty), float(config.error_bound)]])

    # ---------------------------------------------------------------- references
    def _set_bank(self, refs: Sequence[Reference]) -> None:
        t = max(r.n_steps for r in refs)
        shape = (len(refs), t, 3)
        self.bank_pos = np.zeros(shape)
        self.bank_vel = np.zeros(shape)
        self.bank_acc = np.zeros(shape)
        self.bank_len = np.zeros(len(refs), dtype=np.int64)
        self.bank_start = np.zeros(len(refs), dtype=np.int64)
        for j, r in enumerate(refs):
            self.bank_pos[j, :r.n_steps] = r.pos
            self.bank_pos[j, r.n_steps:] = r.pos[-1]
            self.bank_vel[j, :r.n_steps] = r.vel
            self.bank_acc[j, :r.n_steps] = r.acc
            self.bank_len[j] = r.n_steps
            self.bank_start[j] = r.metric_start
        self.refs = list(refs)

    def draw_random_bank(self, rng: np.random.Generator, size: int) -> None:
        """Draw ``size`` seeded random references (training curves) into the bank."""
        seeds = rng.integers(0, 2**31 - 1, size=size)
        self._set_bank([make_reference("random", duration=self.cfg.episode_duration,
                                       seed=int(s), dt=self.dt) for s in seeds])

    # ------------------------------------------------------------------- episode
    def reset_one(self, i: int, rng: np.random.Generator, ref_choice: int) -> None:
        """Reset member ``i``: noise seed and parameters from ``rng``, reference ``ref_choice``."""
        p = self.cfg.params
        if self.cfg.randomize is not None:
            p = p.randomize(rng, self.cfg.randomize)
        self.noise_seed[i] = int(rng.integers(0, 2**63 - 1))
        self.batch.reset_one(i, seed_state=seed_states([int(self.noise_seed[i])])[0],
                             packed_params=pack_params(p))
        self.ref_idx[i] = ref_choice
        self.k[i] = 0
        self.prev_action[i] = 0.0
        self.ep_sse[i] = 0.0
        self.ep_count[i] = 0.0
        self.ep_return[i] = 0.0

    def advance(self, action: np.ndarray) -> bool:
        """Advance every member by one agent step with ``action`` in [-1, 1].

        One compiled call (:func:`ztt_env.envs.task_kernel.task_step`) runs the
        window and computes reward, flags, the window's RMS errors and the next
        observation. ``action`` must be a float64 array of shape
        (n, 3). The results are written into arrays allocated afresh on each
        call (so a caller may keep them without a copy): ``_reward``,
        ``_term``, ``_trunc`` (n,), ``_err_rms`` (n, 6), true (0:3) and
        measured (3:6) [m, rad], and ``_obs`` (see :meth:`last_obs`).

        Returns
        -------
        bool
            Whether some member terminated or was truncated on this step.

        Raises
        ------
        ValueError
            If ``action`` has a non-finite entry.
        """
        b = self.batch
        st = b.st
        n = self.n
        obs = np.empty((n, self.obs_dim), dtype=np.float32)
        reward = np.empty(n)
        term = np.empty(n, dtype=bool)
        trunc = np.empty(n, dtype=bool)
        err_rms = np.empty((n, 6))
        code = task_step(b.pp, st.x, st.xdot, st.v, st.v_lag, st.h, st.q_meas, st.vel, st.rng,
                         b.cp, b.cs, b.acc, self.bank_pos, self.bank_vel, self.bank_acc,
                         self.bank_len, self.bank_start, self.ref_idx, self.k, self.decim,
                         action, self._cfg, self.residual, self._reward_true, self.la_offsets,
                         self.has_ndo, self.prev_action, self.ep_sse, self.ep_count,
                         self.ep_return, obs, reward, term, trunc, err_rms)
        if code >= 0:
            raise ValueError(f"action contains a non-finite value {float(action.flat[code])!r}; "
                             "actions must be finite, in [-1, 1]")
        self._obs, self._reward, self._term, self._trunc, self._err_rms = (
            obs, reward, term, trunc, err_rms)
        return code == -2

    def last_obs(self) -> np.ndarray:
        """Return the observation computed by the last :meth:`advance` (n, obs_dim), float32.

        Equal to :meth:`observe` until a member is reset. Not a copy: the next
        :meth:`advance` writes a new array.
        """
        return self._obs

    def observe(self) -> np.ndarray:
        """Return the observation of every member, shape (n, obs_dim), float32."""
        out = np.empty((self.n, self.obs_dim), dtype=np.float32)
        observe_into(out, self.batch.st, self.batch.cs, self.bank_pos, self.bank_len,
                     self.ref_idx, self.k, self.la_offsets, self.has_ndo, self.prev_action)
        return out

    def episode_metrics(self, i: int) -> dict[str, Any]:
        """Metrics of member ``i``'s episode so far (µm / µrad, over the reference proper)."""
        c = max(self.ep_count[i], 1.0)
        rmse = np.sqrt(self.ep_sse[i] / c) * 1e6
        axes = ("Z", "theta_x", "theta_y")
        return {
            "rmse_true": dict(zip(axes, rmse[0:3].tolist(), strict=True)),
            "rmse_measured": dict(zip(axes, rmse[3:6].tolist(), strict=True)),
            "units": {"Z": "um", "theta_x": "urad", "theta_y": "urad"},
            "n_samples": int(self.ep_count[i]),
            "return": float(self.ep_return[i]),
        }
