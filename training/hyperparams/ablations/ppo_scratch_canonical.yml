# Ablation of ppo_scratch.yml (issue 28 item 2): obs_frame canonical (the base face renamed to face 0, the command folded into one sector, tensegrity_gym.frames.CanonicalNames)
# PPO from scratch (issue 28): the learnable action and observation design, rl-zoo3 format
# (python -m training.rl --algo ppo -conf training/hyperparams/ppo_scratch.yml).
#
# - action_mode "target": an action is a target shape around neutral (rest lengths neutral x (1 + 0.3 a)),
#   tracked at full cable speed. With rest-length rates (the default interface) any bias of an untrained
#   policy integrates into shape drift and collapse; with targets, exploration noise wobbles the shape about
#   neutral and a zero action stands still.
# - obs_frame "command": node positions / velocities turned into the command's frame, rest lengths as
#   deviations: the heading and the yaw drop out, so the network need not learn the task's yaw symmetry.
# - frame_skip 25: a decision every 50 ms (5 of the env's 10 ms steps); max_episode_steps 200 keeps 10 s
#   episodes. gamma 0.98 at 50 ms is a ~1 s horizon, about one tip. n_timesteps counts decisions:
#   8e5 decisions = 4M env steps of 10 ms.
Tensegrity/SixBar-v0: &recipe
  n_timesteps: !!float 8e5
  policy: 'MlpPolicy'
  n_envs: 8
  normalize: true
  env_kwargs:
    action_mode: target
    target_scale: 0.3
    obs_frame: canonical
    frame_skip: 25
    max_episode_steps: 200
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-0.5, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[256, 256], vf=[256, 256]))"

# The same recipe on the other robots (issue 28 item 4): targets in each robot's motor space (paired motors,
# rod lengths), the canonical frame of its own symmetry group.
Tensegrity/SixBarPaired-v0: *recipe
Tensegrity/SixBarUnderactuated-v0: *recipe
Tensegrity/CenterPayload-v0: *recipe
Tensegrity/SixBarRodActuated-v0: *recipe
