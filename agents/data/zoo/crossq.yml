# RL Baselines3 Zoo hyperparameters of CrossQ for ZTTStage-v2 (ztt's agents/data/zoo/crossq.yml).
# The env: a residual over SMC-NDO with the shipped tuned gains, on the domain-randomised
# training plants; each episode a random training curve of one speed band or rest-to-rest
# moves (agents.rl.zoo.BandCurves), 2 s of path, 2700 agent steps at 1 kHz.
# python -m rl_zoo3.train --algo crossq --env ZTTStage-v2 --gym-packages ztt_env \
#     --conf-file agents/data/zoo/crossq.yml
# The Zoo's MuJoCo settings of CrossQ (sb3-contrib) but the critic's width: 256 x 256 as
# the Zoo's Pendulum-v1 entry (2048 x 2048 runs at a few steps per second on a CPU core).
ZTTStage-v2:
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  buffer_size: 1000000
  learning_rate: !!float 1e-3
  learning_starts: 5000
  policy_delay: 3
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]))"
  env_kwargs:
    base_controller: tuned_smc_ndo
    randomize: true
  env_wrapper:
    - agents.rl.zoo.BandCurves
