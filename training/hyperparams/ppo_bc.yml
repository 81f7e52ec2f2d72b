# PPO fine-tuning from a behaviour-cloned / DAgger policy (thesis ch. 7.2.2: learn on top of the imitation
# policy), rl-zoo3 format. The shipped run (pretrained/SixBar-v0/ppo):
#   tensegrity-gym train-rl --algo ppo --env Tensegrity/SixBar-v0 -conf training/hyperparams/ppo_bc.yml \
#       --init-from-bc pretrained/SixBar-v0/dagger_state --critic-warmup 100000
# No env_kwargs here: the env gets the BC policy's obs_mode ("state" for dagger_state, "sensors" for bc).
# --init-from-bc replaces the actor with the BC network (its observation in the command frame, the BC
# hidden layers, tanh-squashed gSDE) and switches off VecNormalize's observation normalisation (the BC
# network carries its own); rewards are still normalised. The critic starts fresh: --critic-warmup trains
# it alone first, and the small learning rate and target_kl keep PPO near the policy it was handed.
# Measured (benchmarks/rl_baselines.md): every learning rate from 3e-5 to 3e-6 drifted the sensor BC
# policy of pretrained/SixBar-v0/bc, and it fell below the health limit more often, not less. From the
# state DAgger policy, 3e-6 with the warm-up rolled faster (40.3 -> 46.1 cm/s) and kept 24/24 episodes
# within the rules.
Tensegrity/SixBar-v0:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: true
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
