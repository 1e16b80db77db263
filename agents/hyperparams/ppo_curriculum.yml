# PPO without a base controller, with the arrival-tolerance curriculum of
# agents/curriculum.py: the training envs start at 2 m and 0.5 m of sway and narrow
# linearly to the env's 0.3 m and 0.1 m over the first 98k steps (evaluation always at
# the env's tolerances). Otherwise ppo_scratch.yml:
# `python train.py --hyperparams agents/hyperparams/ppo_curriculum.yml --seed S`
# (docs/agents.md, learning curves). Rollouts of 8 x 1024 transitions and 5 epochs
# of minibatches of 512: a quarter of the gradient steps per transition of ppo.yml's
# default block, so that a run fits a shared 2-core machine in about 15 minutes.
default:
  n_timesteps: 147456     # 18 rollouts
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
    steps: 98304                     # 12 rollouts

crane_env/CraneSwayDamping-v0: {}
