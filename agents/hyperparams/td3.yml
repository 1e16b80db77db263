# TD3 hyperparameters, keyed by env id; `default:` applies to every env.
default:
  n_timesteps: 200000
  n_envs: 4
  policy: MlpPolicy
  normalize: true
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  action_noise:
    sigma: 0.1
  policy_kwargs:
    net_arch: [256, 256]
  eval_freq: 40000
  eval_episodes: 8
  save_freq: 20000

crane_env/CraneTransport-v0: {}

crane_env/CraneSwayDamping-v0: {}
