# RL Baselines3 Zoo hyperparameters of TQC for ZTTStage-v2 (ztt's agents/data/zoo/tqc.yml).
# The env: a residual over SMC-NDO with the shipped tuned gains, on the domain-randomised
# training plants; each episode a random training curve of one speed band or rest-to-rest
# moves (agents.rl.zoo.BandCurves), 2 s of path, 2700 agent steps at 1 kHz.
# python -m rl_zoo3.train --algo tqc --env ZTTStage-v2 --gym-packages ztt_env \
#     --conf-file agents/data/zoo/tqc.yml
# The Zoo's MuJoCo defaults of TQC (sb3-contrib), not tuned here.
ZTTStage-v2:
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  learning_starts: 10000
  env_kwargs:
    base_controller: tuned_smc_ndo
    randomize: true
  env_wrapper:
    - agents.rl.zoo.BandCurves
