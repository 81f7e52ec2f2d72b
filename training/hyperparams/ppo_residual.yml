# Residual PPO on top of a fixed policy (training.residual), rl-zoo3 format:
#   tensegrity-gym train-rl --algo ppo --env Tensegrity/SixBar-v0 -conf training/hyperparams/ppo_residual.yml \
#       --residual-on pretrained/SixBar-v0/bc --residual-scale 0.3 --critic-warmup 50000
# The agent's action is a correction: the env acts clip(base(obs) + 0.3 * action, -1, 1). ortho_init
# (SB3's default) starts the action layer at gain 0.01, so the first policy is the base policy to
# within ~1e-2; the critic starts fresh, hence the warm-up. Observations are normalised (the base
# policy reads the raw ones inside the wrapper). gSDE as in ppo.yml: correlated exploration.
Tensegrity/SixBar-v0:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: true
  env_kwargs:
    obs_mode: 'sensors'
  n_steps: 1024
  batch_size: 256
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  clip_range: 0.2
  target_kl: 0.02
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_sde: true
  sde_sample_freq: 4
  policy_kwargs: "dict(log_std_init=-3, activation_fn=nn.Tanh, net_arch=dict(pi=[128, 128], vf=[256, 256]))"
