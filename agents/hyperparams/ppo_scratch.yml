# PPO without a base controller (learning from scratch) on the env's own reward:
# `python train.py --hyperparams agents/hyperparams/ppo_scratch.yml --seed S`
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

crane_env/CraneTransport-v0: {}

crane_env/CraneSwayDamping-v0: {}
