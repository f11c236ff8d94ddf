"""Gymnasium environments around the simulated stage: single and native vector env."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from ztt_env.envs.task import RESET_OPTIONS, StageTask, TaskConfig, resolve_reference
from ztt_env.metrics import DISPLAY_SCALE
from ztt_env.paper import AXIS_LABELS
from ztt_env.params import DT_TOLERANCE, RandomizationSpec, StageParams
from ztt_env.references import Reference
from ztt_env.validation import check_choice

__all__ = ["ZTTStageEnv", "ZTTStageVectorEnv"]


def _reject_unknown(cls: str, unknown: dict[str, Any]) -> None:
    """Raise a ValueError naming unknown keyword arguments and the valid ones."""
    if unknown:
        valid = ["render_mode", *TaskConfig.argument_names()]
        raise ValueError(f"{cls}: unknown argument(s) {sorted(unknown)}; valid: {valid}")


def _parse_options(options: dict[str, Any] | None, n: int,
                   dt: float) -> tuple[list[Reference | None], list[StageParams | None]]:
    """Check ``reset(options=...)`` and return a reference and a plant per member (or None).

    ``options["reference"]`` is one fixed reference for all members or (vector
    env) a list of ``n``; ``options["plant_params"]`` one StageParams or a list of ``n``.
    """
    if options is None:
        return [None] * n, [None] * n
    if not isinstance(options, dict):
        raise ValueError(f"options={options!r} must be a dict with keys in {list(RESET_OPTIONS)}")
    unknown = sorted(set(options) - set(RESET_OPTIONS))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; allowed: {list(RESET_OPTIONS)}")

    def per_member(key: str, value: Any) -> list[Any]:
        if value is None:
            return [None] * n
        if isinstance(value, (list, tuple)):
            if n == 1 or len(value) != n:
                raise ValueError(f"options[{key!r}] is a list of {len(value)}; give one value"
                                 + ("" if n == 1 else f" or a list of num_envs={n}"))
            return list(value)
        return [value] * n

    refs = per_member("reference", options.get("reference"))
    resolved: dict[int, Reference] = {}  # one Reference per distinct argument object
    ref_out: list[Reference | None] = []
    for r in refs:
        if r is None:
            ref_out.append(None)
            continue
        if id(r) not in resolved:
            resolved[id(r)] = resolve_reference(r, dt)
        ref_out.append(resolved[id(r)])
    plants = per_member("plant_params", options.get("plant_params"))
    for p in plants:
        if p is not None and not isinstance(p, StageParams):
            raise ValueError(f"options['plant_params']={p!r} must be a StageParams (or a "
                             "list of them, one per sub-env)")
        if p is not None and abs(p.dt - dt) > DT_TOLERANCE:
            raise ValueError(f"options['plant_params'] dt={p.dt!r} s differs from the env's "
                             f"dt={dt!r} s")
    return ref_out, plants


class ZTTStageEnv(gym.Env):
    r"""Residual tracking control of the 3-DOF (Z, θx, θy) piezo flexure stage.

    ## Description
    The agent adds a bounded correction to a base controller (the paper's PID,
    SMC or SMC-NDO) that tracks a reference on the simulated stage of docs/model.md
    (modal dynamics, Bouc–Wen hysteresis, coupling, probe noise and 16-bit
    ADC, amplifier limits). Plant and base controller run at 10 kHz; the agent
    acts every ``control_decimation`` samples (default 10: 1 kHz).

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: per axis, the residual effort is
    ``action * residual_scale`` [effort units], held over the decimation window
    and added to the base effort. With ``base_controller="none"`` the action is
    the whole effort.

    An *effort unit* is the input unit of the paper's identified transfer
    functions: one unit moves the nominal stage statically by 0.743 µm (Z),
    0.488 µrad (θx) and 1.080 µrad (θy) (the TFs' DC gains, docs/model.md §2).

    ## Observation Space
    A flat ``float32`` Box (unbounded) of ``3 · (4 + n + 1)`` entries for a
    lookahead of ``n`` samples, the same for every base controller: 30 with the
    default ``lookahead=(5, 10)`` (:mod:`ztt_env.envs.layout`):

    | Num | Name | Unit | Normalisation |
    |-----|------|------|---------------|
    | 0-2 | measured tracking error q_meas - q_des | m, rad, rad | / (1e-7, 1e-6, 1e-6) |
    | 3-5 | velocity estimate | m/s, rad/s | / (1e-4, 2e-3, 1e-3) |
    | 6-8 | base controller effort | effort units | / 20 |
    | 9-11 | NDO disturbance estimate (0 for a base without an NDO) | effort units | / 20 |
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
    probe leaves its range. Truncated at the end of the reference. The step
    that ends an episode reports ``info["episode_metrics"]``: RMSE over the
    reference proper in µm / µrad (``rmse_true_um_urad``,
    ``rmse_measured_um_urad``, units in ``units``), ``n_samples``,
    ``path_fraction``, ``terminated``, ``ended_early`` (terminated before the
    path proper began: the RMSEs are NaN) and ``return``. Every step's
    ``info`` holds the window's RMS errors in SI (``error_true_rms_m_rad``,
    ``error_measured_rms_m_rad``, (3,) [m, rad]).

    ## Arguments
    - ``reference``: ``"random"`` (default: a fresh seeded curve at every
      reset), a name (``"star"``, ``"logo"``, ``"spiral"``, ``"staircase"``,
      ``"sine"``, ``"chirp"``), a :class:`~ztt_env.references.Reference` at
      the plant's ``dt``, an ``(n, 3)`` SI array or a CSV path.
    - ``reference_split``: ``"train"`` (default) or ``"validation"``: the
      seed range of the random curves (:mod:`ztt_env.protocol`).
    - ``reference_options``: options of the random curves, passed to
      ``make_reference("random", ...)`` (``kind``: ``"sines"`` or
      ``"moves"``; ``max_freq``, ``min_freq``, ``min_scale``,
      ``n_components``, ``ramp``, ``amplitude``, ``lead_in``, ``dwell``);
      their length is ``episode_duration``. The vector env also
      takes a list of such dicts: member ``i`` draws its curves with item
      ``i mod len(list)`` (e.g. one speed band per member).
    - ``base_controller``: ``"pid"``, ``"smc"``, ``"smc_ndo"`` (default),
      ``"none"`` (the paper's gains), ``"tuned_smc_ndo"`` (SMC-NDO with the
      shipped tuned gains), any other name of the ``ztt.controllers`` entry
      points, or a :class:`ztt_env.loop.Controller` instance (its ``dt`` must be
      the plant's).
    - ``residual_scale``: effort of a full action per axis [effort units];
      default (None) per base controller: a tenth of the effort that cancels
      its measured error, so that random full-range actions (an RL
      learner's initial exploration) end no episode early
      (:mod:`ztt_env.envs.defaults`: SMC-NDO 0.033, 2.1, 0.085).
    - ``control_decimation``: plant samples per agent step, default 10.
    - ``episode_duration``: length of the path proper of random references
      [s], default 2; an episode also covers the 0.5 s lead-in and 0.2 s
      dwell, i.e. ``(episode_duration + 0.7) / (dt · control_decimation)``
      agent steps (2700 by default).
    - ``plant_params``: :class:`~ztt_env.StageParams`, or the path of a ``--plant`` file such
      as a ``ztt identify`` twin (``twin.json``); default nominal.
    - ``randomize``: a :class:`~ztt_env.RandomizationSpec` drawn anew at each reset
      (``True``: its defaults, as a config file can say it).
    - ``lookahead``: ``(n, spacing)``: n future reference samples, spacing in agent steps.
    - ``reward_weights``: per-axis weights (3,); ``action_penalty``; ``reward_pose``.
    - ``error_bound``: safety bound on the true error [m or rad]; default
      (None) per base controller, so that it reaches the path on the default
      curves (:mod:`ztt_env.envs.defaults`: SMC-NDO 3e-5, PID 7e-4).
    - ``render_mode``: ``"rgb_array"`` draws reference and measured pose so far.

    An unknown argument raises a ``ValueError`` that lists the valid ones.
    ``reset(options=...)`` takes ``"reference"`` and ``"plant_params"``.

    ## Version History
    - v2: the default ``residual_scale`` is a tenth of v1's (a tenth of the
      base's cancelling effort): v1's full action ended every episode early at
      an RL learner's initial exploration.
    - v1: one observation layout for every base (the NDO slot is 0 without an
      NDO: 30 entries by default, where v0 had 27 for PID, SMC and "none");
      a base with a compiled linear residual law (:class:`baselines.LinearResidual`)
      takes its law's defaults.
    - v0: first release; per-base defaults of ``residual_scale`` and ``error_bound``,
      a fresh random curve per episode in the vector env, units in the info keys.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, *,
                 reference: Any = "random",
                 reference_split: str = "train",
                 reference_options: dict[str, Any] | None = None,
                 base_controller: Any = "smc_ndo",
                 residual_scale: Any = None,
                 control_decimation: int = 10,
                 episode_duration: float = 2.0,
                 plant_params: StageParams | str | Path | None = None,
                 randomize: RandomizationSpec | bool | None = None,
                 lookahead: tuple[int, int] = (5, 10),
                 reward_weights: tuple[float, float, float] = (1.0, 1.0, 1.0),
                 action_penalty: float = 1e-3,
                 reward_pose: str = "true",
                 error_bound: float | None = None,
                 **unknown: Any) -> None:
        _reject_unknown(type(self).__name__, unknown)
        check_choice("render_mode", render_mode, [None, *self.metadata["render_modes"]])
        self.render_mode = render_mode
        if isinstance(reference_options, (list, tuple)) and len(reference_options) > 1:
            raise ValueError(f"reference_options: a list of {len(reference_options)} option "
                             "sets needs the vector env (ZTTStageVectorEnv, one set per "
                             "sub-env); the single env takes one dict")
        args = locals()
        self.config = TaskConfig(**{k: args[k] for k in TaskConfig.argument_names()})
        self.task = StageTask(self.config, 1)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.task.obs_dim,), np.float32)
        self._history: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the stage and start an episode.

        Parameters
        ----------
        seed : int, optional
            Seeds the env's generator, from which each episode draws (in this
            order) its random curve, its randomised plant and its noise seed.
        options : dict, optional
            For this episode only: ``"reference"`` (a name, a
            :class:`~ztt_env.references.Reference`, an (n, 3) SI array or a
            CSV path) instead of the configured reference, and
            ``"plant_params"`` (a :class:`~ztt_env.StageParams`, used as
            given, no randomisation). Other keys raise a ``ValueError``.
        """
        super().reset(seed=seed)
        ref, plant = _parse_options(options, 1, self.task.dt)
        rows = self.task.layout_for_reset(ref)
        self.task.reset_one(0, self.np_random, override_row=rows[0], plant_params=plant[0])
        self._history = []
        return self.task.observe()[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one action for ``control_decimation`` plant samples.

        ``info`` holds ``error_true_rms_m_rad`` and ``error_measured_rms_m_rad``
        (3,), the step window's RMS error [m, rad]; the step that ends an
        episode adds ``episode_metrics``
        (:meth:`ztt_env.envs.task.StageTask.episode_metrics`, µm / µrad).
        """
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (3,):
            raise ValueError(f"action has shape {a.shape}, expected (3,)")
        task = self.task
        out = task.advance(a.reshape(1, 3))
        rms = out.err_rms[0]
        info: dict[str, Any] = {"error_true_rms_m_rad": rms[0:3],
                                "error_measured_rms_m_rad": rms[3:6]}
        term = bool(out.terminated[0])
        trunc = bool(out.truncated[0])
        if self.render_mode is not None:
            j = int(task.ref_idx[0])
            k = min(int(task.k[0]), int(task.bank_len[j]) - 1)
            self._history.append(np.concatenate([task.bank_pos[j, k], task.batch.st.q_meas[0]]))
        if term or trunc:
            info["episode_metrics"] = task.episode_metrics(0)
        return out.obs[0], float(out.reward[0]), term, trunc, info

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
        for ax, name in enumerate(AXIS_LABELS.values()):
            axs[ax].plot(t, h[:, ax] * DISPLAY_SCALE, "k--", lw=1, label="reference")
            axs[ax].plot(t, h[:, 3 + ax] * DISPLAY_SCALE, lw=1, label="measured")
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

    Sub-env ``i`` is the single env seeded ``seed + i``: it draws every
    episode (its fresh random curve, its randomised plant, its noise seed)
    from its own generator, so the batch steps exactly as a
    ``SyncVectorEnv`` of single envs seeded alike, autoresets included.

    Autoreset follows Gymnasium 1.x's next-step mode: the step after an episode
    ends resets that env (its action is ignored) and returns the first
    observation with reward 0. ``info`` follows Gymnasium's vector layout: a
    value per sub-env with a boolean ``"_key"`` mask. Every step carries
    ``error_true_rms_m_rad`` and ``error_measured_rms_m_rad`` (num_envs, 3)
    [m, rad] (as the single env's info; masked out, and 0, for a sub-env on
    its reset step); the step that ends an episode carries
    ``episode_metrics`` (an object array of dicts, ``None`` where the mask is
    False; µm / µrad), once per episode.

    Parameters
    ----------
    num_envs : int
        Number of plants.
    reference, reference_split, ..., error_bound
        The arguments of :class:`ZTTStageEnv` (same defaults).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 8, *,
                 reference: Any = "random",
                 reference_split: str = "train",
                 reference_options: dict[str, Any] | list[dict[str, Any]] | None = None,
                 base_controller: Any = "smc_ndo",
                 residual_scale: Any = None,
                 control_decimation: int = 10,
                 episode_duration: float = 2.0,
                 plant_params: StageParams | str | Path | None = None,
                 randomize: RandomizationSpec | bool | None = None,
                 lookahead: tuple[int, int] = (5, 10),
                 reward_weights: tuple[float, float, float] = (1.0, 1.0, 1.0),
                 action_penalty: float = 1e-3,
                 reward_pose: str = "true",
                 error_bound: float | None = None,
                 render_mode: str | None = None,
                 **unknown: Any) -> None:
        _reject_unknown(type(self).__name__, unknown)
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be an integer >= 1")
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: the vector env does not render; "
                             "use ZTTStageEnv(render_mode='rgb_array') for one env")
        self.num_envs = int(num_envs)
        args = locals()
        self.config = TaskConfig(**{k: args[k] for k in TaskConfig.argument_names()})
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
        """Reset every sub-env.

        Parameters
        ----------
        seed : int or list of int, optional
            An int gives sub-env ``i`` the seed ``seed + i`` (as
            ``SyncVectorEnv``); a list gives one seed per sub-env.
        options : dict, optional
            For the episodes this reset starts (autoresets go back to the
            configuration): ``"reference"``, one fixed reference or a list of
            ``num_envs``, and ``"plant_params"``, one
            :class:`~ztt_env.StageParams` or a list of ``num_envs`` (e.g. the
            20 randomised test plants in one batch), used as given. Other
            keys raise a ``ValueError``.
        """
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"got {len(seeds)} seeds for num_envs={self.num_envs}")
        ref, plant = _parse_options(options, self.num_envs, self.task.dt)
        self._rngs = [np.random.default_rng(s) for s in seeds]
        rows = self.task.layout_for_reset(ref)
        for i in range(self.num_envs):
            self.task.reset_one(i, self._rngs[i], override_row=rows[i], plant_params=plant[i])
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
            self.task.reset_one(int(i), self._rngs[int(i)])
        self._autoreset[m] = False
        return self.task.observe()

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
        out = task.advance(a)
        reward, term, trunc, rms = out.reward, out.terminated, out.truncated, out.err_rms
        if pending:  # these sub-envs start their next episode now; their step is not reported
            for i in np.flatnonzero(resetting):
                task.reset_one(int(i), self._rngs[int(i)])
            reward[resetting] = 0.0
            term[resetting] = False
            trunc[resetting] = False
            rms[resetting] = 0.0
            obs = task.observe()
            live = ~resetting
        else:
            obs = out.obs
            live = np.ones(self.num_envs, dtype=bool)
        info: dict[str, Any] = {"error_true_rms_m_rad": rms[:, 0:3],
                                "_error_true_rms_m_rad": live,
                                "error_measured_rms_m_rad": rms[:, 3:6],
                                "_error_measured_rms_m_rad": live.copy()}
        if out.any_ended or pending:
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
