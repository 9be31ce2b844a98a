# Stock stable-baselines3 SAC on the car track (rl-baselines3-zoo format; see
# scripts/train_sb3.py and docs/sb3.md, "Stock RL"). SB3's defaults (one gradient step
# per env step, lr 3e-4, batch 256, automatic entropy) with a small network for CPU
# speed; not tuned (compute). The same settings serve every state-observation car id.
lopal/CarTrackStrict-v0: &car
  n_envs: 1
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  normalize: true
  learning_rate: !!float 3e-4
  buffer_size: 300000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  learning_starts: 5000
  ent_coef: auto
  policy_kwargs:
    net_arch: [64, 64]
lopal/CarTrack-v0: *car
lopal/CarTrackRandom-v0: *car
