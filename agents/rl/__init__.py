"""Residual reinforcement learning with stable-baselines3 (the ``rl`` extra: SB3, torch).

- :mod:`agents.rl.vec_env`: the SB3 ``VecEnv`` adapter over the native vector env;
- :mod:`agents.rl.shaping`: the ``VecEnvWrapper`` that selects features and pays
  the reward relative to the base;
- :mod:`agents.rl.training_env`: the shaped batch of a config;
- :mod:`agents.rl.features`: which observation entries the actor and critic see;
- :mod:`agents.rl.policies`: the asymmetric actor-critic policies;
- :mod:`agents.rl.learners`: SAC, TD3 and PPO whose residual is zero as built;
- :mod:`agents.rl.feedforward`: the least-squares fit the actor starts from;
- :mod:`agents.rl.agent`: a trained SB3 agent and its files;
- :mod:`agents.rl.runs`: a training run's directory (its files, resuming);
- :mod:`agents.rl.figures`: the validation curve's figure;
- :mod:`agents.rl.train`: the training loop (validation, checkpoints, best agent).
- :mod:`agents.rl.zoo`: the RL Zoo's hyperparameter files, their env wrapper, a Zoo
  model as a policy (the ``zoo`` extra: ``rl-zoo3``, ``sb3-contrib``).

These modules import SB3 and torch; ``import agents.rl`` alone does not.
"""
