# RLlib PPO hyperparameters (train.py --engine rllib), keyed by env id; `default:` applies to every env.
# Keys besides the ones below go to PPOConfig.training(...) as they are (RLlib's names).
default:
  n_timesteps: 400000
  num_env_runners: 0              # 0: sample in the driver; N: N remote env-runner actors (1 CPU each)
  num_envs_per_env_runner: 8
  normalize: true                 # MeanStdFilter on observations (statistics saved with the policy)
  rollout_fragment_length: 256    # per env: 8 x 256 = 2048 transitions per iteration (runners 0/1)
  train_batch_size_per_learner: 2048
  minibatch_size: 256
  num_epochs: 10
  gamma: 0.99
  lambda_: 0.95
  lr: 3.0e-4
  clip_param: 0.2
  entropy_coeff: 0.0
  vf_clip_param: 1000.0
  model:                          # DefaultModelConfig fields
    fcnet_hiddens: [128, 128]
    fcnet_activation: tanh
    vf_share_layers: false
  eval_freq: 40000
  eval_episodes: 8
  save_freq: 40000

crane_env/CraneTransport-v0:
  n_timesteps: 400000

crane_env/CraneSwayDamping-v0:
  n_timesteps: 300000
