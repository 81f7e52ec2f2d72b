# SAC hyper-parameters, rl-zoo3 format (python -m rl_zoo3.train --algo sac --gym-packages tensegrity_gym
# -conf training/hyperparams/sac.yml, or python -m training.rl --algo sac).
#
# Observation: obs_mode "state" (the env default, 98-dim and Markov); see ppo.yml for why, and
# --env-kwargs '{"obs_mode": "sensors"}' for the 44-dim onboard-sensing variant.
#
# gamma 0.99 (~1 s horizon at 10 ms steps; higher slows Q bootstrapping), a 10k-step random warm-up
# (10 episodes), gSDE for temporally correlated exploration, observations normalised (mixed m and m/s
# scales) but not rewards (SAC's entropy tuning expects the raw reward scale).
Tensegrity/SixBar-v0:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 1
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  use_sde: true
  policy_kwargs: "dict(log_std_init=-3, net_arch=[256, 256])"

Tensegrity/SixBarPaired-v0:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 1
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  use_sde: true
  policy_kwargs: "dict(log_std_init=-3, net_arch=[256, 256])"
