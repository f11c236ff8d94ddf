"""Gymnasium environments around the simulated stage: single and native vector env."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from ztt_env.envs.task import StageTask, TaskConfig

__all__ = ["ZTTStageEnv", "ZTTStageVectorEnv"]


class ZTTStageEnv(gym.Env):
    r"""Residual tracking control of the 3-DOF (Z, θx, θy) piezo flexure stage.

    ## Description
    The agent adds a bounded correction to a base controller (the paper's PID,
    SMC or SMC-NDO) that tracks a reference on the simulated stage of MODEL.md
    (modal dynamics, Bouc–Wen hysteresis, coupling, probe noise and 16-bit
    ADC, amplifier limits). Plant and base controller run at 10 kHz; the agent
    acts every ``control_decimation`` samples (default 10: 1 kHz).

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: per axis, the residual effort is
    ``action * residual_scale`` [effort units], held over the decimation window
    and added to the base effort. With ``base_controller="none"`` the action is
    the whole effort.

    ## Observation Space
    A flat ``float32`` Box (unbounded); with the default ``lookahead=(5, 10)``
    and SMC-NDO it has 3·(3 + 1 + 5 + 1) = 30 entries:

    | Num | Name | Unit | Normalisation |
    |-----|------|------|---------------|
    | 0-2 | measured tracking error q_meas - q_des | m, rad, rad | / (1e-7, 1e-6, 1e-6) |
    | 3-5 | velocity estimate | m/s, rad/s | / (1e-4, 2e-3, 1e-3) |
    | 6-8 | base controller effort | effort units | / 20 |
    | 9-11 | NDO disturbance estimate (SMC-NDO only) | effort units | / 20 |
    | next 3n | reference j*spacing steps ahead minus now | m, rad | / (12e-6, 370e-6, 220e-6) |
    | last 3 | previous action | - | none |

    ## Rewards
    ``-Σ_ax w_ax · mean_window(e_ax²) / s_ax²`` with ``s = (1e-7, 1e-6, 1e-6)``
    and weights normalised to sum 1, minus ``action_penalty · |a|²``. The error
    is the true pose's by default (``reward_pose="measured"`` for the sensor's).
    A termination costs another 100.

    ## Starting State
    At rest at the zero pose, bias voltage on every actuator, controller state
    zero; the reference starts at the origin with a minimum-jerk lead-in.

    ## Episode End
    Terminated when the true error exceeds ``error_bound`` on an axis or a
    probe leaves its range. Truncated at the end of the reference.

    ## Arguments
    - ``reference``: a name (``"star"``, ``"logo"``, ``"spiral"``, ``"staircase"``,
      ``"sine"``, ``"chirp"``), ``"random"`` (seeded smooth curves drawn at each
      reset), a :class:`~ztt_env.references.Reference`, an ``(n, 3)`` SI array
      or a CSV path.
    - ``base_controller``: ``"pid"``, ``"smc"``, ``"smc_ndo"``, ``"none"`` or a
      :class:`baselines.Controller` instance with its gains.
    - ``residual_scale``: effort of a full action per axis [effort units], default 0.5.
    - ``control_decimation``: plant samples per agent step, default 10.
    - ``episode_duration``: length of the path proper of random references
      [s], default 2; an episode also covers the 0.5 s lead-in and 0.2 s
      dwell, i.e. ``(episode_duration + 0.7) / (dt · control_decimation)``
      agent steps (2700 by default).
    - ``plant_params``: :class:`~ztt_env.StageParams` (default nominal).
    - ``randomize``: a :class:`~ztt_env.RandomizationSpec` drawn anew at each reset.
    - ``lookahead``: ``(n, spacing)``: n future reference samples, spacing in agent steps.
    - ``reward_weights``: per-axis weights (3,); ``action_penalty``; ``reward_pose``.
    - ``error_bound``: safety bound on the true error [m or rad], default 5e-5.
    - ``render_mode``: ``"rgb_array"`` draws reference and measured pose so far.

    ## Version History
    - v0: first release.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}; allowed: "
                             f"{self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.config = TaskConfig(**kwargs)
        self.task = StageTask(self.config, 1)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.task.obs_dim,), np.float32)
        self._history: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the stage; ``seed`` seeds noise, randomisation and random references."""
        super().reset(seed=seed)
        if self.task.random_ref:
            self.task.draw_random_bank(self.np_random, 1)
        self.task.reset_one(0, self.np_random, 0)
        self._history = []
        return self.task.observe()[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one action for ``control_decimation`` plant samples."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (3,):
            raise ValueError(f"action has shape {a.shape}, expected (3,)")
        task = self.task
        task.advance(a.reshape(1, 3))
        obs = task._obs[0]
        rms = task._err_rms[0]
        info: dict[str, Any] = {"error_true_rms": rms[0:3], "error_measured_rms": rms[3:6]}
        term = bool(task._term[0])
        trunc = bool(task._trunc[0])
        if self.render_mode is not None:
            k = min(int(self.task.k[0]), int(self.task.bank_len[0]) - 1)
            self._history.append(np.concatenate([self.task.bank_pos[0, k],
                                                 self.task.batch.st.q_meas[0]]))
        if term or trunc:
            info["episode_metrics"] = task.episode_metrics(0)
        return obs, float(task._reward[0]), term, trunc, info

    def render(self) -> np.ndarray | None:
        """Return an RGB image (H, W, 3) of reference vs measured pose so far."""
        if self.render_mode != "rgb_array":
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axs = plt.subplots(3, 1, figsize=(6, 5), sharex=True)
        h = np.array(self._history) if self._history else np.zeros((1, 6))
        t = np.arange(len(h)) * self.task.dt * self.task.decim
        for ax, name in enumerate(("Z [um]", "theta_x [urad]", "theta_y [urad]")):
            axs[ax].plot(t, h[:, ax] * 1e6, "k--", lw=1, label="reference")
            axs[ax].plot(t, h[:, 3 + ax] * 1e6, lw=1, label="measured")
            axs[ax].set_ylabel(name)
        axs[0].legend(loc="upper right", fontsize=7)
        axs[-1].set_xlabel("t [s]")
        fig.tight_layout()
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
        plt.close(fig)
        return img


class ZTTStageVectorEnv(VectorEnv):
    """Native batched version of :class:`ZTTStageEnv`: all plants in one compiled call.

    Autoreset follows Gymnasium 1.x's next-step mode: the step after an episode
    ends resets that env (its action is ignored) and returns the first
    observation with reward 0. ``info`` follows Gymnasium's vector layout: a
    value per sub-env with a boolean ``"_key"`` mask. Every step carries
    ``error_true_rms`` and ``error_measured_rms`` (num_envs, 3) [m, rad]
    (as the single env's info; masked out, and 0, for a sub-env on its reset
    step); the step that ends an episode carries ``episode_metrics`` (an
    object array of dicts, ``None`` where the mask is False), once per
    episode. Random references come from a bank of
    ``n_ref_bank`` seeded curves drawn at each ``reset(seed=...)``; each
    sub-env picks one at its own resets.

    Parameters
    ----------
    num_envs : int
        Number of plants.
    **kwargs
        The arguments of :class:`ZTTStageEnv`.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 8, **kwargs: Any) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be an integer >= 1")
        render_mode = kwargs.pop("render_mode", None)
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: the vector env does not render; "
                             "use ZTTStageEnv(render_mode='rgb_array') for one env")
        self.num_envs = int(num_envs)
        self.config = TaskConfig(**kwargs)
        self.task = StageTask(self.config, self.num_envs)
        self.single_action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (self.task.obs_dim,),
                                                   np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.num_envs, 3), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf,
                                            (self.num_envs, self.task.obs_dim), np.float32)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._rngs: list[np.random.Generator] = []

    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env; an int seed gives sub-env ``i`` the seed ``seed + i``."""
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"got {len(seeds)} seeds for num_envs={self.num_envs}")
        self._rngs = [np.random.default_rng(s) for s in seeds]
        if self.task.random_ref:
            bank_rng = np.random.default_rng(None if seeds[0] is None else seeds[0])
            self.task.draw_random_bank(bank_rng, self.config.n_ref_bank)
        for i in range(self.num_envs):
            self._reset_member(i)
        self._autoreset[:] = False
        return self.task.observe(), {}

    def reset_members(self, mask: np.ndarray) -> np.ndarray:
        """Reset the sub-envs selected by ``mask`` now (same-step autoreset).

        For wrappers with same-step semantics (SB3's ``VecEnv``): call it right
        after a :meth:`step` in which those sub-envs ended. Each selected
        sub-env starts its next episode from its own generator, exactly as the
        next-step autoreset would, and its pending next-step reset is cancelled;
        the other sub-envs are untouched.

        Parameters
        ----------
        mask : numpy.ndarray of bool, shape (num_envs,)
            The sub-envs to reset.

        Returns
        -------
        numpy.ndarray, shape (num_envs, obs_dim), float32
            The observation of every sub-env (the first one for those reset).
        """
        m = np.asarray(mask)
        if m.shape != (self.num_envs,) or m.dtype != bool:
            raise ValueError(f"mask must be a bool array of shape ({self.num_envs},), got "
                             f"dtype {m.dtype} shape {m.shape}")
        if not self._rngs:
            raise RuntimeError("call reset() before reset_members()")
        for i in np.flatnonzero(m):
            self._reset_member(int(i))
        self._autoreset[m] = False
        return self.task.observe()

    def _reset_member(self, i: int) -> None:
        rng = self._rngs[i]
        choice = int(rng.integers(0, len(self.task.refs))) if self.task.random_ref else 0
        self.task.reset_one(i, rng, choice)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        """Step every sub-env (next-step autoreset)."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 3):
            raise ValueError(f"actions have shape {a.shape}, expected ({self.num_envs}, 3)")
        pending = bool(self._autoreset.any())
        if pending:
            resetting = self._autoreset.copy()
            a = a.copy()  # never write into the caller's array
            a[resetting] = 0.0
        task = self.task
        ended = task.advance(a)
        reward, term, trunc, rms = task._reward, task._term, task._trunc, task._err_rms
        if pending:  # these sub-envs start their next episode now; their step is not reported
            for i in np.flatnonzero(resetting):
                self._reset_member(int(i))
            reward[resetting] = 0.0
            term[resetting] = False
            trunc[resetting] = False
            rms[resetting] = 0.0
            obs = task.observe()
            live = ~resetting
        else:
            obs = task.last_obs()
            live = np.ones(self.num_envs, dtype=bool)
        info: dict[str, Any] = {"error_true_rms": rms[:, 0:3], "_error_true_rms": live,
                                "error_measured_rms": rms[:, 3:6],
                                "_error_measured_rms": live.copy()}
        if ended or pending:
            done = term | trunc
            if done.any():
                metrics = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done):
                    metrics[i] = task.episode_metrics(int(i))
                info["episode_metrics"] = metrics
                info["_episode_metrics"] = done.copy()
            self._autoreset = done
        # else nothing ended and nothing was pending: the flags stay all False
        return obs, reward, term, trunc, info
