# SAC hyperparameters of the residual self-motion agents, one entry per env id, in
# rl-baselines3-zoo's format (its hyperparams/<algo>.yml), used as they are by both
#   python -m agents.train --algo sac --task redundant
#   python -m rl_zoo3.train --algo sac --env Puma560AvoidRedundant-v0 --gym-packages puma_gym \
#       --conf-file agents/hyperparams/sac.yml
# Keys of an entry: n_timesteps (default budget, env steps summed over the n_envs envs),
# n_envs (agents.train: > 1 trains on the batched env, analytic plant; rl_zoo3: n_envs copies
# of the env in a DummyVecEnv, the env's default plant), policy, any SAC(...) argument,
# policy_kwargs (plain YAML; agents.train maps activation_fn by torch.nn name), env_kwargs
# (the agent's interface kwargs of the env, saved in the checkpoint's config.json, plus the
# training randomisation, which agents.train checks and applies separately), env_wrapper
# (the training reward agents.residual.ResidualReward and its RewardConfig, the only wrapper
# agents.train accepts). agents.train reads further settings of its own from the top-level
# "agents.train" mapping (eval_freq / eval_scenarios: periodic deterministic evaluation;
# train_episode_s: single env only, truncate training episodes, s), which rl_zoo3 ignores.
# Plain data (yaml.safe_load in agents.train): nothing is evaluated.
Puma560AvoidRedundant-v0: &redundant
  n_timesteps: 50000       # 250 episodes of 8 s at 25 Hz (what the shared 2 cores allow)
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
    <<: &interface        # the agents' interface (puma_gym.SELF_MOTION_INTERFACE)
      base_controller: smc_mdi1
      avoidance: none
      reference_mode: clik
      self_motion_scale: 0.5
      self_motion_hold: first_order   # continuous null-space velocity (no velocity jumps)
      action_repeat: 40      # 25 Hz policy, 1 kHz controller
      # the training distribution is agents.train's scenario_pool (below); rl_zoo3 runs get
      # the thesis scenario unless env_kwargs add a randomisation
    # the obstacle may move (its velocity is observed): the pool has moving entries;
    # the leaderboard evaluates the agent in this interface
    moving_obstacle: true
  env_wrapper:
    - agents.residual.ResidualReward:
        config:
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
          w_termination: 500.0     # a collision must not end the penalties early (blocking tier)
# The thesis task: the null space is joint 6 alone, which moves neither the tool point nor
# links 2-3; trained with the same settings to show what the residual can(not) do there.
Puma560AvoidSelfMotion-v0:
  <<: *redundant
  n_timesteps: 40000
  env_kwargs: *interface   # static obstacle (no moving entries in its training)
# agents.train's periodic evaluation (rl_zoo3 reads only the env-id entries above and has
# its own --eval-freq / --eval-episodes)
agents.train:
  Puma560AvoidRedundant-v0:
    eval_freq: 20000
    eval_scenarios: 0        # model selection: the last weights (stated before evaluating)
    # the training distribution over the tiers, moving obstacle included
    # (leaderboard/train_pool.py, version 2, seed 1014)
    scenario_pool:
      file: pools/train_pool_v2.json
      sha256: 51637e2530ef104ef1ecfec5ef675d353701763e7db5cf713a0aaf5aa65618bc
  Puma560AvoidSelfMotion-v0:
    eval_freq: 20000
    eval_scenarios: 4
