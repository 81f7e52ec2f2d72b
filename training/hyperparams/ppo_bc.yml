# PPO fine-tuning from a behaviour-cloned policy (thesis ch. 7.2.2: learn on top of the imitation policy),
# rl-zoo3 format:
#   tensegrity-gym train-rl --algo ppo --env Tensegrity/SixBar-v0 -conf training/hyperparams/ppo_bc.yml \
#       --init-from-bc pretrained/SixBar-v0/bc --critic-warmup 100000
# --init-from-bc replaces the actor with the BC network (sensor observation in the command frame, the BC
# hidden layers, tanh-squashed gSDE) and switches off VecNormalize's observation normalisation (the BC
# network carries its own); rewards are still normalised. The critic starts fresh, so the updates are
# kept small (low learning rate, target_kl) to avoid undoing the BC actor while the critic learns: with
# learning_rate 3e-5 / target_kl 0.02 the held-out evaluation return rose 633 -> 700 over the first 100k steps,
# then fell to 200-430 by 500k (clip fraction 0.35-0.41). At 1e-5 / 0.01 over 300k steps the policy kept
# 1 of 8 held-out episodes within the health limit (its BC start: 6 of 8); 3e-6 with --critic-warmup 100000
# kept 4 of 8. Use: --init-from-bc PATH --critic-warmup 100000.
Tensegrity/SixBar-v0:
  n_timesteps: !!float 3e5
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
  learning_rate: !!float 3e-6
  clip_range: 0.1
  target_kl: 0.01
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_sde: true
  sde_sample_freq: 4
  policy_kwargs: "dict(log_std_init=-3, net_arch=dict(pi=[256, 256, 256], vf=[256, 256]))"
