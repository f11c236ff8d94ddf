"""The parts of stable-baselines3 that agents.rl overrides or calls privately keep their shape.

``agents.rl`` subclasses SB3's learners, policies, features extractor,
``VecEnv`` and callback, and calls a few private methods (``policy._predict``,
``VecEnv._get_indices``, ...). pyproject.toml pins SB3 to the minor version
these are tested against; this test fails first when another version changes
one of them, naming it, before a training run misbehaves.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO, SAC, TD3  # noqa: E402
from stable_baselines3.common.base_class import BaseAlgorithm  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm  # noqa: E402
from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel, BasePolicy  # noqa: E402
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor  # noqa: E402
from stable_baselines3.common.utils import update_learning_rate  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper  # noqa: E402
from stable_baselines3.sac.policies import SACPolicy  # noqa: E402
from stable_baselines3.td3.policies import TD3Policy  # noqa: E402

#: What agents.rl overrides (o) or calls (c) and the parameter names it relies on, in order.
SIGNATURES: list[tuple[str, Callable[..., Any], list[str]]] = [
    # agents.rl.learners._ZeroWarmup
    ("o", OffPolicyAlgorithm._sample_action, ["self", "learning_starts", "action_noise",
                                             "n_envs"]),
    ("o", BaseAlgorithm._update_learning_rate, ["self", "optimizers"]),
    ("c", update_learning_rate, ["optimizer", "learning_rate"]),
    ("c", BaseAlgorithm.predict, ["self", "observation", "state", "episode_start",
                                  "deterministic"]),
    ("c", BaseAlgorithm.load, ["path", "env", "device", "custom_objects", "print_system_info",
                               "force_reset", "kwargs"]),
    ("c", BaseAlgorithm.learn, ["self", "total_timesteps", "callback", "log_interval",
                                "tb_log_name", "reset_num_timesteps", "progress_bar"]),
    ("c", BaseAlgorithm.set_random_seed, ["self", "seed"]),
    ("c", OffPolicyAlgorithm.save_replay_buffer, ["self", "path"]),
    ("c", OffPolicyAlgorithm.load_replay_buffer, ["self", "path", "truncate_last_traj"]),
    # agents.rl.policies
    ("o", BaseFeaturesExtractor.__init__, ["self", "observation_space", "features_dim"]),
    ("o", SACPolicy.make_actor, ["self", "features_extractor"]),
    ("o", TD3Policy.make_actor, ["self", "features_extractor"]),
    ("o", SACPolicy._get_constructor_parameters, ["self"]),
    ("o", TD3Policy._get_constructor_parameters, ["self"]),
    # agents.rl.agent.ResidualAgent.act: SB3's predict step by step
    ("c", BasePolicy._predict, ["self", "observation", "deterministic"]),
    ("c", SACPolicy._predict, ["self", "observation", "deterministic"]),
    ("c", TD3Policy._predict, ["self", "observation", "deterministic"]),
    ("c", ActorCriticPolicy._predict, ["self", "observation", "deterministic"]),
    ("c", BaseModel.set_training_mode, ["self", "mode"]),
    ("c", BasePolicy.unscale_action, ["self", "scaled_action"]),
    # agents.rl.vec_env.ZTTStageSB3VecEnv and agents.rl.shaping.ResidualShaping
    ("o", VecEnv.__init__, ["self", "num_envs", "observation_space", "action_space"]),
    ("o", VecEnv.reset, ["self"]),
    ("o", VecEnv.step_async, ["self", "actions"]),
    ("o", VecEnv.step_wait, ["self"]),
    ("o", VecEnv.close, ["self"]),
    ("o", VecEnv.get_attr, ["self", "attr_name", "indices"]),
    ("o", VecEnv.set_attr, ["self", "attr_name", "value", "indices"]),
    ("o", VecEnv.env_method, ["self", "method_name", "method_args", "indices",
                              "method_kwargs"]),
    ("o", VecEnv.env_is_wrapped, ["self", "wrapper_class", "indices"]),
    ("o", VecEnv.get_images, ["self"]),
    ("c", VecEnv._get_indices, ["self", "indices"]),
    ("c", VecEnv._reset_seeds, ["self"]),
    ("c", VecEnv._reset_options, ["self"]),
    ("o", VecEnvWrapper.__init__, ["self", "venv", "observation_space", "action_space"]),
    ("o", VecEnvWrapper.reset, ["self"]),
    ("o", VecEnvWrapper.step_async, ["self", "actions"]),
    ("o", VecEnvWrapper.step_wait, ["self"]),
    # agents.rl.train._Validation
    ("o", BaseCallback._on_step, ["self"]),
]

#: Private attributes agents.rl reads, by the class whose source sets them.
ATTRIBUTES: list[tuple[type, str]] = [
    (BaseAlgorithm, "self._last_obs"),  # the warm-up's action on the current observation
    (BaseAlgorithm, "self._n_updates"),  # the critic-only updates
    (BaseAlgorithm, "self._logger"),  # validation scores in TensorBoard once learn() started
    (SAC, "self.ent_coef_optimizer"),  # held at learning rate 0 in the warm-up
    (VecEnv, "self._seeds"),  # the seeds of the next reset
    (VecEnv, "self._options"),  # the options of the next reset
    (VecEnv, "self.reset_infos"),
]


@pytest.mark.parametrize(("kind", "func", "names"), SIGNATURES,
                         ids=[f"{k}:{f.__qualname__}" for k, f, _ in SIGNATURES])
def test_sb3_signatures_are_the_ones_the_overrides_are_written_for(
        kind: str, func: Callable[..., Any], names: list[str]) -> None:
    got = list(inspect.signature(func).parameters)
    what = "overrides" if kind == "o" else "calls"
    assert got == names, f"agents.rl {what} {func.__qualname__}{names}; SB3 now has {got}"


@pytest.mark.parametrize(("cls", "attribute"), ATTRIBUTES,
                         ids=[f"{c.__name__}:{a}" for c, a in ATTRIBUTES])
def test_sb3_still_sets_the_private_attributes_read(cls: type, attribute: str) -> None:
    assert attribute in inspect.getsource(cls), f"{cls.__name__} no longer sets {attribute}"


def test_the_learners_policy_aliases_and_classes() -> None:
    """``agents.rl.learners.policy_class`` takes SB3's ``MlpPolicy`` of each algorithm."""
    for algo in (SAC, TD3, PPO):
        assert issubclass(algo.policy_aliases["MlpPolicy"], BasePolicy)
    assert issubclass(SAC, OffPolicyAlgorithm) and issubclass(TD3, OffPolicyAlgorithm)
