# PPO hyper-parameters, rl-zoo3 format (python -m rl_zoo3.train --algo ppo --gym-packages tensegrity_gym
# -conf training/hyperparams/ppo.yml, or python -m training.rl --algo ppo).
#
# Observation: the env default obs_mode "state" (98-dim: node positions relative to the centre of mass,
# node velocities, actuated rest lengths, command). It is Markov (velocities included), so a memoryless
# MLP can act on it; "sensors" (44-dim, no velocities) is the onboard-sensing variant for later
# sim-to-real / imitation work: pass --env-kwargs '{"obs_mode": "sensors"}' (rl-zoo3: --env-kwargs obs_mode:"'sensors'").
#
# 10 ms control steps: gamma 0.995 gives a ~2 s horizon (one tip from a base triangle to the next takes
# on the order of a second at 0.2 m/s cable speed). gSDE resampled every 4 steps (40 ms) gives temporally
# correlated exploration: white noise on rest-length velocities at 100 Hz integrates to almost nothing.
# normalize: positions (m), velocities (m/s) and rest lengths (m) have very different scales.
# learning_rate 1e-4 and target_kl 0.03: with 3e-4 and no target_kl, a first run showed approx_kl 0.4-0.7 and
# clip fractions near 0.8 (updates far outside the trust region).
Tensegrity/SixBar-v0:
  n_timesteps: !!float 5e6
  policy: 'MlpPolicy'
  n_envs: 8
  normalize: true
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  clip_range: 0.2
  target_kl: 0.03
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_sde: true
  sde_sample_freq: 4
  policy_kwargs: "dict(log_std_init=-2, ortho_init=False, activation_fn=nn.Tanh, net_arch=dict(pi=[256, 256], vf=[256, 256]))"

Tensegrity/SixBarPaired-v0:
  n_timesteps: !!float 5e6
  policy: 'MlpPolicy'
  n_envs: 8
  normalize: true
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  clip_range: 0.2
  target_kl: 0.03
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_sde: true
  sde_sample_freq: 4
  policy_kwargs: "dict(log_std_init=-2, ortho_init=False, activation_fn=nn.Tanh, net_arch=dict(pi=[256, 256], vf=[256, 256]))"
