"""Configuration of a residual agent: what it was trained on, how, and its observation layout.

One :class:`AgentConfig` is saved beside every model (in ``agent.json``), so an
agent can be rebuilt, evaluated and resumed with the very env it learned on.
The config never names a test reference (docs/model.md §7): training and
validation use ``random`` curves only.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from baselines import GAINS, Controller, LinearResidual, make_controller
from ztt_env import StageParams
from ztt_env.params import DEFAULT_DT
from ztt_env.validation import check_int, check_per_axis

__all__ = ["ALGOS", "BASES", "FEATURES", "INITS", "CURVES",
           "LOOKAHEAD_SAMPLES", "LINEAR_LOOKAHEAD", "AgentConfig", "default_lookahead",
           "base_controller", "law_from_record"]

#: Algorithms by name: the SB3 learners and ``"linear"``, the fitted linear residual law
#: alone (:mod:`agents.linear.train`, the default of ``ztt train``).
ALGOS: tuple[str, ...] = ("sac", "td3", "ppo", "linear")
#: Base controllers by name (``"none"``: the agent is the whole controller).
BASES: tuple[str, ...] = ("smc_ndo", "smc", "pid", "none")
#: Observation feature sets the policy sees (see :mod:`agents.rl.features`).
FEATURES: tuple[str, ...] = ("all", "reference")
#: Training/validation curve families (see :mod:`agents.validation`).
CURVES: tuple[str, ...] = ("bands+moves", "bands", "single")
#: Spacing of the default reference lookahead [plant samples] (10 ms at 10 kHz), whatever
#: the agent's rate (``control_decimation``).
LOOKAHEAD_SAMPLES: int = 100
#: The linear agent's default lookahead ``(n, spacing in plant samples)``: 8 samples 1 ms
#: apart (1-8 ms ahead). Chosen on validation curves over the shipped tuned SMC-NDO
#: gains: the fit with it scored 0.819 before the axis guard, with (5, 100) 0.929
#: (docs/agents.md).
LINEAR_LOOKAHEAD: tuple[int, int] = (8, 10)
#: Initialisations of the actor before RL: ``"zero"`` (the base alone) or ``"lstsq"`` (a
#: linear policy fitted by least squares on training curves, :mod:`agents.rl.feedforward`).
INITS: tuple[str, ...] = ("lstsq", "zero")


def default_lookahead(control_decimation: int, algo: str = "sac") -> tuple[int, int]:
    """Return the default lookahead ``(n, spacing)`` for an agent step of ``control_decimation``.

    For an SB3 learner five samples :data:`LOOKAHEAD_SAMPLES` plant samples
    apart (10-50 ms ahead); for the linear agent :data:`LINEAR_LOOKAHEAD`
    (1-8 ms ahead). The spacing is in agent steps, at least 1.
    """
    n, samples = LINEAR_LOOKAHEAD if algo == "linear" else (5, LOOKAHEAD_SAMPLES)
    return n, max(1, round(samples / int(control_decimation)))


def _nonneg(name: str, value: Any) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name}={value!r} must be a finite number >= 0")
    return v


def base_controller(base: str, gains: dict[str, Any] | None = None,
                    dt: float = DEFAULT_DT) -> Controller:
    """Build the base :class:`baselines.Controller` (paper gains unless ``gains``)."""
    return make_controller(base, gains if base != "none" else None, dt=dt)


def law_from_record(data: dict[str, Any], dt: float = DEFAULT_DT) -> LinearResidual:
    """Rebuild a :class:`baselines.LinearResidual` from its ``to_dict`` record.

    Parameters
    ----------
    data : dict
        The record: ``base``, ``gains`` (the gains the law was fitted over;
        None: the paper's), ``weights``, ``scale``, ``lookahead``, ``squash``,
        and optionally ``hysteresis`` and ``hysteresis_cutoff`` (absent: a
        law without the hysteresis inputs).
    dt : float
        Sample period of the base [s].

    Returns
    -------
    LinearResidual

    Raises
    ------
    ValueError
        On invalid gains or law; KeyError on a record without a key above.
    """
    base = base_controller(data["base"], data["gains"], dt)
    return LinearResidual(base, data["weights"], data["scale"], data["lookahead"],
                          data["squash"], hysteresis=data.get("hysteresis"),
                          hysteresis_cutoff=data.get("hysteresis_cutoff"))


@dataclass(frozen=True)
class AgentConfig:
    """Everything that defines a residual agent's training run.

    Parameters
    ----------
    algo : {"sac", "td3", "ppo", "linear"}
        The learner (``"linear"``: the fitted linear residual law, no RL).
    base : {"smc_ndo", "smc", "pid", "none"}
        Base controller; ``gains`` its gains (None: the paper's Table 2).
    gains_file : str or None
        Where ``gains`` came from (recorded only).
    timesteps : int
        Env steps (agent steps, summed over the sub-envs) to train, >= 1.
    n_envs : int
        Plants stepped together in the native vector env.
    seed : int
        Seed of the learner and of the env streams.
    residual_scale : float or tuple of 3 float or None
        Effort of a full action per axis [effort units], >= 0 as the env
        takes it (0: that axis has no residual); None:
        :func:`agents.env_settings.default_bound` (the env's default for the base
        controller; with ``init="lstsq"`` or the linear agent
        :data:`agents.env_settings.BOUND_FACTOR` times the base's cancelling effort).
    features : {"all", "reference"}
        What the policy sees: the whole observation (the default; with
        ``init="lstsq"`` the fit is then run in the loop and weighs each axis's
        error, velocity, base effort and NDO estimate beside its lookahead), or
        only the reference lookahead and the previous action (a feed-forward
        residual that cannot feed sensor noise back).
    critic_features : {"all", "reference"} or None
        What the critic sees; None: ``"all"`` for SAC and TD3 (an asymmetric
        actor-critic: the critic knows the tracking error the actor does not
        see), ``features`` for PPO (whose shared extractor takes one view).
    init : {"lstsq", "zero"}
        The actor before RL: a linear policy fitted by least squares on
        training curves (:mod:`agents.rl.feedforward`: in the loop with
        ``features="all"``, a feed-forward of the lookahead with
        ``"reference"``; needs a linear actor), or zero
        (the base alone). Either way the agent as built is exactly zero; the
        fit is the first stage of :func:`agents.rl.train.train`.
    curves : {"bands+moves", "bands", "single"}
        Curves of the least-squares fit, the reward weights, the RL stage's
        episodes and validation: ``"bands"``, a curve in each speed band of
        :data:`ztt_env.protocol.SPEED_BANDS` in turn (the bands span the test
        shapes' definitions; in the RL env, sub-env ``i`` draws in band ``i mod
        4``); ``"bands+moves"`` (the default), those and the rest-to-rest
        moves of :data:`ztt_env.protocol.MOVES_BAND` (``i mod 5``); or
        ``"single"``, all drawn with ``reference_options``.
    relative_reward : bool
        Pay the reward relative to the base controller's on the same curve,
        plant and sensor noise (:class:`agents.rl.shaping.ResidualShaping`): the
        error no action changes is taken out of the critic's targets.
    rate_penalty, action_penalty : float
        Reward penalties on ``|a_t - a_{t-1}|²`` and ``|a_t|²`` (actions in [-1, 1]).
    reward_weights : tuple of 3 float or None
        Per-axis reward weights; None: ``1 / e_base²`` from the base's
        true-pose RMSE on training curves, so that each axis counts by its
        error relative to the base (the score of docs/model.md §7).
    episode_duration : float
        Path proper of the training curves [s].
    reference_options : dict
        Options of the ``random`` training curves (``max_freq``, ...), passed to the env.
    randomize : bool
        Train on domain-randomised plants (docs/model.md §2) as well.
    plant : dict, optional
        The nominal plant as :meth:`ztt_env.StageParams.to_dict` gives it (``ztt train
        --plant``, e.g. a ``ztt identify`` twin): training, its randomised plants and
        validation run on it; default (None) the paper's stage.
    control_decimation : int
        Plant samples per agent step. Default 1: the residual acts at the
        plant's 10 kHz, every sample, like the base controller (the env's
        own default is 10, 1 kHz). A linear feedback residual held over 10
        samples cannot do what one updated every sample does (docs/agents.md,
        "Why the agent acts at 10 kHz").
    lookahead : tuple of 2 int, optional
        ``(n, spacing)`` of the reference lookahead in the observation, the
        spacing in agent steps; None (the default): :func:`default_lookahead`
        (an SB3 learner: 5 samples 10 ms apart, 10-50 ms ahead; the linear
        agent: 8 samples 1 ms apart).
    base_law : dict, optional
        A fitted linear residual law (:meth:`baselines.LinearResidual.to_dict`,
        e.g. a linear agent's ``law``) that becomes the base an SB3 learner
        adds its residual to, in place of ``base`` with ``gains`` (whose base
        it must have): the RL policy then starts at that law (a zero residual
        on top of it), and validation scores relative to it.
    hysteresis : bool
        The linear agent's law also weighs the nominal inverse-hysteresis
        feed-forward of the reference, split into its high- and low-passed parts
        (:class:`baselines.LinearResidual`); default True. SB3 learners
        ignore it.
    hyper : dict
        Learner hyperparameters (see :func:`agents.hyper.default_hyper`).
    val_every : int
        Env steps between validations.
    val_curves : int
        Validation curves per speed group (each group: a spread of ``random``
        curves of the validation split; see :mod:`agents.validation`).
    """

    algo: str = "sac"
    base: str = "smc_ndo"
    gains: dict[str, Any] | None = None
    gains_file: str | None = None
    timesteps: int = 300_000
    n_envs: int = 16
    seed: int = 0
    residual_scale: tuple[float, float, float] | None = None
    features: str = "all"
    critic_features: str | None = None
    init: str = "lstsq"
    curves: str = "bands+moves"
    relative_reward: bool = True
    rate_penalty: float = 0.0
    action_penalty: float = 1e-3
    reward_weights: tuple[float, float, float] | None = None
    episode_duration: float = 2.0
    reference_options: dict[str, Any] = field(default_factory=dict)
    randomize: bool = True
    plant: dict[str, Any] | None = None
    control_decimation: int = 1
    lookahead: tuple[int, int] | None = None
    base_law: dict[str, Any] | None = None
    hysteresis: bool = True
    hyper: dict[str, Any] = field(default_factory=dict)
    val_every: int = 50_000
    val_curves: int = 4

    def __post_init__(self) -> None:
        if self.plant is not None:
            self.nominal_plant()  # an invalid plant fails here, in one line
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algorithm {self.algo!r}; allowed: {list(ALGOS)}")
        if self.base not in BASES:
            raise ValueError(f"unknown base controller {self.base!r}; allowed: {list(BASES)}")
        if self.features not in FEATURES:
            raise ValueError(f"features={self.features!r}; allowed: {list(FEATURES)}")
        if self.critic_features is not None and self.critic_features not in FEATURES:
            raise ValueError(f"critic_features={self.critic_features!r}; allowed: "
                             f"{list(FEATURES)}")
        if self.features == "all" and self.critic_view == "reference":
            raise ValueError("critic_features='reference' with features='all': the critic "
                             "sees at least what the actor sees; allowed pairs (features, "
                             "critic_features): (reference, reference), (reference, all), "
                             "(all, all)")
        if self.algo == "ppo" and self.critic_view != self.features:
            raise ValueError(f"critic_features={self.critic_features!r}: PPO's critic sees what "
                             f"its actor sees (features={self.features!r})")
        if self.curves not in CURVES:
            raise ValueError(f"curves={self.curves!r}; allowed: {list(CURVES)}")
        if self.init not in INITS:
            raise ValueError(f"init={self.init!r}; allowed: {list(INITS)}")
        check_int("timesteps", self.timesteps, lo=1)
        check_int("n_envs", self.n_envs, lo=1)
        check_int("val_every", self.val_every, lo=1)
        check_int("val_curves", self.val_curves, lo=1)
        check_int("seed", self.seed, lo=0)
        check_int("control_decimation", self.control_decimation, lo=1)
        _nonneg("rate_penalty", self.rate_penalty)
        _nonneg("action_penalty", self.action_penalty)
        if self.residual_scale is not None:  # the env's rule: 1 or 3 finite values >= 0
            object.__setattr__(self, "residual_scale", check_per_axis(
                "residual_scale", self.residual_scale, strictly_positive=False))
        if self.reward_weights is not None:
            object.__setattr__(self, "reward_weights",
                               tuple(float(x) for x in self.reward_weights))
        la = self.lookahead
        if la is None:
            la = default_lookahead(self.control_decimation, self.algo)
        object.__setattr__(self, "lookahead", tuple(int(x) for x in la))
        if not (math.isfinite(self.episode_duration) and self.episode_duration > 0):
            raise ValueError(f"episode_duration={self.episode_duration!r} must be > 0 [s]")
        if self.gains is not None and self.base != "none":
            GAINS[self.base].from_dict(self.gains)
        if self.base_law is not None:
            if self.algo == "linear":
                raise ValueError("base_law is the base of an SB3 learner; the linear agent "
                                 "fits its own law over base")
            if self.base_law.get("base") != self.base:
                raise ValueError(f"base_law's base {self.base_law.get('base')!r} is not the "
                                 f"config's base {self.base!r}")
            if self.base_law.get("gains") != self.gains:
                raise ValueError("base_law's gains are not the config's gains: the base is "
                                 "the law's, with the gains it was fitted over")
            try:
                law_from_record(self.base_law)  # a valid law, or a ValueError now
            except (KeyError, TypeError) as exc:
                raise ValueError(f"base_law is not a linear law's record ({exc!r})") from exc

    @property
    def critic_view(self) -> str:
        """What the critic sees (``critic_features`` resolved)."""
        if self.critic_features is not None:
            return self.critic_features
        return self.features if self.algo == "ppo" else "all"

    def controller(self, dt: float = DEFAULT_DT) -> Controller:
        """Return the base :class:`baselines.Controller` (``base_law`` if given)."""
        if self.base_law is not None:
            return law_from_record(self.base_law, dt)
        return base_controller(self.base, self.gains, dt)

    def replace(self, **changes: Any) -> AgentConfig:
        """Return a copy with ``changes`` applied (validated again).

        A new ``control_decimation`` or ``algo`` without a ``lookahead``
        re-derives the lookahead if it was the default one, so that it stays
        as far ahead in plant time.
        """
        d = asdict(self)
        if (({"control_decimation", "algo"} & set(changes)) and "lookahead" not in changes
                and tuple(self.lookahead) == default_lookahead(self.control_decimation,
                                                               self.algo)):
            d["lookahead"] = None
        d.update(changes)
        return AgentConfig(**d)

    def nominal_plant(self) -> StageParams:
        """Return the nominal plant: :attr:`plant` (validated), or the paper's stage."""
        return StageParams() if self.plant is None else StageParams.from_dict(self.plant)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-serialisable dict."""
        d = asdict(self)
        for k in ("residual_scale", "reward_weights", "lookahead"):
            if d[k] is not None:
                d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AgentConfig:
        """Build from :meth:`to_dict`'s output; unknown keys raise a ``ValueError``."""
        names = {f.name for f in fields(cls)}
        extra = sorted(set(data) - names)
        if extra:
            raise ValueError(f"agent config has unknown keys {extra}; allowed: {sorted(names)}")
        d = dict(data)
        # records from before these fields: a zero-initialised actor, a critic of the same view
        d.setdefault("init", "zero")
        d.setdefault("hysteresis", False)  # a linear law fitted without the hysteresis inputs
        d.setdefault("relative_reward", False)
        d.setdefault("curves", "single")
        d.setdefault("features", "reference")
        d.setdefault("critic_features", d.get("features", "reference"))
        d.setdefault("control_decimation", 10)  # the agents' default until it became 1
        for k in ("residual_scale", "reward_weights", "lookahead"):
            if d.get(k) is not None:
                d[k] = tuple(d[k])
        return cls(**d)
