# Stock stable-baselines3 PPO on the car track (rl-baselines3-zoo format; see
# scripts/train_sb3.py). Tuned on held-out tracks (see docs/car.md, "Stock RL").
lopal/CarTrack-v0:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  normalize: true
  n_steps: 512
  batch_size: 256
  gamma: 0.99
  gae_lambda: 0.95
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs:
    log_std_init: -1.0
    net_arch: [64, 64]
