# RL Baselines3 Zoo hyperparameters of RecurrentPPO for ZTTStage-v2 (ztt's agents/data/zoo/ppo_lstm.yml).
# The env: a residual over SMC-NDO with the shipped tuned gains, on the domain-randomised
# training plants; each episode a random training curve of one speed band or rest-to-rest
# moves (agents.rl.zoo.BandCurves), 2 s of path, 2700 agent steps at 1 kHz.
# python -m rl_zoo3.train --algo ppo_lstm --env ZTTStage-v2 --gym-packages ztt_env \
#     --conf-file agents/data/zoo/ppo_lstm.yml
# RecurrentPPO (sb3-contrib): the policy of the Zoo's PendulumNoVel-v1 entry (an LSTM of 64
# for actor and critic, normalize), the rest as ppo.yml; not tuned here.
ZTTStage-v2:
  normalize: true
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpLstmPolicy'
  n_steps: 256
  batch_size: 128
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(
                    ortho_init=False,
                    activation_fn=nn.ReLU,
                    lstm_hidden_size=64,
                    enable_critic_lstm=True,
                    net_arch=dict(pi=[64], vf=[64])
                  )"
  env_kwargs:
    base_controller: tuned_smc_ndo
    randomize: true
  env_wrapper:
    - agents.rl.zoo.BandCurves
