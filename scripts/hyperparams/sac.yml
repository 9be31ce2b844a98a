# Stock stable-baselines3 SAC on the car track (rl-baselines3-zoo format; see
# scripts/train_sb3.py and docs/car.md, "Stock RL").
lopal/CarTrackStrict-v0:
  n_envs: 1
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  normalize: true
  learning_rate: !!float 7.3e-4
  buffer_size: 300000
  batch_size: 256
  gamma: 0.99
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  learning_starts: 10000
  ent_coef: auto
  policy_kwargs:
    net_arch: [64, 64]
