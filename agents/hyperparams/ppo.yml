# PPO hyperparameters of the residual self-motion agents, one entry per env id, in
# rl-baselines3-zoo's format (same layout as sac.yml, whose header describes the keys).
# Used as they are by both
#   python -m agents.train --algo ppo --task redundant
#   python -m rl_zoo3.train --algo ppo --env Puma560AvoidRedundant-v0 --gym-packages puma_gym \
#       --conf-file agents/hyperparams/ppo.yml
# Plain data (yaml.safe_load in agents.train).
Puma560AvoidRedundant-v0: &redundant
  n_timesteps: 128000       # 640 episodes of 8 s at 25 Hz (what the shared 2 cores allow)
  n_envs: 32
  policy: MlpPolicy
  learning_rate: 3.0e-4
  n_steps: 200             # one full episode of each env per rollout (6400 samples)
  batch_size: 640
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_sde: true
  sde_sample_freq: 25      # a new exploration matrix every second
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -2.0
    ortho_init: false
  env_kwargs:
    <<: &interface        # the agents' interface (puma_gym.SELF_MOTION_INTERFACE)
      base_controller: smc_mdi1
      avoidance: none
      reference_mode: clik
      self_motion_scale: 0.5
      self_motion_hold: first_order   # continuous null-space velocity (no velocity jumps)
      action_repeat: 40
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
Puma560AvoidSelfMotion-v0:
  <<: *redundant
  n_timesteps: 64000
  env_kwargs: *interface   # static obstacle (no moving entries in its training)
# agents.train's periodic evaluation (rl_zoo3 reads only the env-id entries above and has
# its own --eval-freq / --eval-episodes)
agents.train:
  Puma560AvoidRedundant-v0:
    eval_freq: 32000
    eval_scenarios: 0        # model selection: the last weights (stated before evaluating)
    # the training distribution over the tiers, moving obstacle included
    # (leaderboard/train_pool.py, version 2, seed 1014)
    scenario_pool:
      file: pools/train_pool_v2.json
      sha256: 51637e2530ef104ef1ecfec5ef675d353701763e7db5cf713a0aaf5aa65618bc
  Puma560AvoidSelfMotion-v0:
    eval_freq: 20000
    eval_scenarios: 4
