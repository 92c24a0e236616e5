# SAC hyperparameters of the residual self-motion agents, one entry per task preset
# (agents.residual.TASK_PRESETS), as rl-baselines3-zoo's hyperparams/<algo>.yml.
# Keys: n_timesteps (default budget, env steps summed over the n_envs envs), n_envs
# (> 1: the batched env, analytic plant), policy, any SAC(...) argument, policy_kwargs
# (plain YAML; activation_fn by torch.nn name), env_kwargs (agent interface kwargs of the
# env, saved in the checkpoint), train_episode_s (single env only: truncate training
# episodes, s), reward (agents.residual.RewardConfig), eval_freq / eval_scenarios
# (periodic deterministic evaluation). Plain data (yaml.safe_load): nothing is evaluated.
redundant: &redundant
  n_timesteps: 100000      # 500 episodes of 8 s at 25 Hz (the validation return peaks by then)
  n_envs: 32
  policy: MlpPolicy
  learning_rate: 3.0e-4
  buffer_size: 300000
  batch_size: 256
  ent_coef: auto
  gamma: 0.99              # 25 Hz decisions: a horizon of ~4 s
  tau: 0.02
  # a rollout = 25 steps of the 32 envs (1 s each), then 80 gradient steps (UTD 0.1); the
  # gSDE noise matrix is resampled at each rollout only: exploration is smooth in time
  train_freq: [25, step]
  gradient_steps: 80
  learning_starts: 0
  use_sde: true
  use_sde_at_warmup: true
  sde_sample_freq: -1
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -3.0
  env_kwargs:
    self_motion_scale: 0.5
    self_motion_hold: first_order   # continuous null-space velocity (no velocity jumps)
    action_repeat: 40      # 25 Hz policy, 1 kHz controller
  reward:
    w_clearance: 10.0
    clearance_margin: 0.25
    w_tracking: 0.5
    tracking_ref: 2.0e-4     # 0.2 mm: about what the thesis repulsive velocity costs
    w_torque: 20.0
    torque_threshold: 0.9
    w_joint_range: 1.0
    joint_margin: 0.2        # rad: the penalty starts 11 deg inside the joint range
    w_action: 0.01
    w_action_rate: 50.0
  eval_freq: 20000
  eval_scenarios: 4
# The thesis task: the null space is joint 6 alone, which moves neither the tool point nor
# links 2-3; trained with the same settings to show what the residual can(not) do there.
thesis:
  <<: *redundant
  n_timesteps: 40000
