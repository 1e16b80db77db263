n_timesteps: 400000
n_envs: 8
normalize: true
env_kwargs:
  reward_weights:
    arrival_sway: 20.0
  randomization: field_train
eval_freq: 40000
eval_episodes: 16
save_freq: 40000
eval_randomization: field_train
residual:
  base: LQR
  scale: 0.25
  shaping:
    potential: 20.0
policy: MlpPolicy
n_steps: 1024
batch_size: 512
n_epochs: 5
gamma: 0.99
gae_lambda: 0.95
learning_rate: 0.0001
clip_range: 0.2
ent_coef: 0.0
policy_kwargs:
  net_arch:
  - 128
  - 128
  log_std_init: -2.0
target_kl: 0.015
