# PPO without a base controller, with the gated arrival curriculum of
# agents/curriculum.py: the training envs start with moves of a tenth of the drawn
# ones, 2 m and 0.5 m of tolerance and the drive-rest thresholds 30 times the env's,
# and move linearly to the task as specified over 295k steps counted only while at
# least 30 % of the recent training episodes arrive (the evaluation always on the task
# as specified). Otherwise ppo_scratch.yml's settings, for 983k steps (120 rollouts):
# `python train.py --hyperparams agents/hyperparams/ppo_curriculum.yml --seed S`
# (docs/agents.md, learning curves).
default:
  n_timesteps: 983040     # 120 rollouts
  n_envs: 8
  policy: MlpPolicy
  normalize: true
  n_steps: 1024            # per env and rollout: 8 x 1024 = 8192 transitions
  batch_size: 512
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -1.0
  eval_freq: 24576
  eval_episodes: 16
  save_freq: 49152

crane_env/CraneTransport-v0:
  curriculum:
    position_tolerance: [2.0, 0.3]   # [m]
    sway_tolerance: [0.5, 0.1]       # [m]
    rest_speed_scale: [30.0, 1.0]    # [-] times 1e-3 rad/s and 1e-2 m/s
    move_scale: [0.1, 1.0]           # [-] share of the drawn move
    steps: 294912                    # 36 rollouts while the gate is open
    gate: 0.3                        # share of the last 100 training episodes arriving

crane_env/CraneSwayDamping-v0: {}
