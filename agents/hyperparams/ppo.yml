# PPO hyperparameters, keyed by env id; `default:` applies to every env.
default:
  n_timesteps: 400000
  n_envs: 8
  policy: MlpPolicy
  normalize: true          # VecNormalize on observations and rewards
  n_steps: 256             # per env and rollout: 8 x 256 = 2048 transitions
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -1.0     # initial exploration std 0.37 of the action range: less random drifting
  eval_freq: 40000
  eval_episodes: 8
  save_freq: 40000

crane_env/CraneTransport-v0:
  # 80k steps (10 rollouts, two evaluations): in the 0.4M-step runs of seeds 0 and 4
  # (the shipped agent) the first evaluation, at 40k steps, was the best of ten and
  # every later one lower; the learning rate is constant, so a shorter run follows
  # the same trajectory and keeps the same best checkpoint, bit for bit
  n_timesteps: 80000
  # residual agent on the gain-scheduled LQR (agents/residual.py): the crane gets
  # clip(a_LQR + 0.25 a_RL); a zero residual is the LQR itself. Scale 0.25: on the LQR
  # with the shaped reference, 0.5 drifted 4 s slower by the end of training
  # (docs/evaluation/validation/README.md). (`fade: [0.3, 0.6]` hands the last 0.3 m
  # to the LQR alone; not better on the validation seeds.) The shipped agent's
  # settings: reward shaping on the sway the LQR's plan does not have (potential-based:
  # leaves the best policy unchanged) and a conservative PPO, which drifts far less
  # from the LQR than the default settings (validation README, fifth section).
  residual: {base: LQR, scale: 0.25, shaping: {potential: 20.0}}
  learning_rate: 1.0e-4
  n_steps: 1024            # per env and rollout: 8 x 1024 = 8192 transitions (~25 episodes)
  batch_size: 512
  n_epochs: 5
  target_kl: 0.015         # stop an update's epochs early past this KL to the old policy
  eval_episodes: 16        # the same held-out episodes at every evaluation
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -2.0     # exploration std 0.14 x scale 0.25 = 3.4 % of full-scale action
  env_kwargs:
    # what the evaluation measures: the sway left at arrival (20 per 0.1 m)
    reward_weights: {arrival_sway: 20.0}

crane_env/CraneSwayDamping-v0:
  n_timesteps: 500000     # the shipped agent's (agents/pretrained/CraneSwayDamping-v0/command.txt)
  residual: {base: LQR, scale: 0.5}   # as for transport: the agent corrects the LQR
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -2.0
