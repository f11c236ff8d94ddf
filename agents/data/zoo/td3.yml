# RL Baselines3 Zoo hyperparameters of TD3 for ZTTStage-v2 (ztt's agents/data/zoo/td3.yml).
# The env: a residual over SMC-NDO with the shipped tuned gains, on the domain-randomised
# training plants; each episode a random training curve of one speed band or rest-to-rest
# moves (agents.rl.zoo.BandCurves), 2 s of path, 2700 agent steps at 1 kHz.
# python -m rl_zoo3.train --algo td3 --env ZTTStage-v2 --gym-packages ztt_env \
#     --conf-file agents/data/zoo/td3.yml
# The Zoo's MuJoCo defaults of TD3, not tuned here.
ZTTStage-v2:
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  learning_starts: 10000
  noise_type: 'normal'
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1
  learning_rate: !!float 1e-3
  batch_size: 256
  policy_kwargs: "dict(net_arch=[400, 300])"
  env_kwargs:
    base_controller: tuned_smc_ndo
    randomize: true
  env_wrapper:
    - agents.rl.zoo.BandCurves
