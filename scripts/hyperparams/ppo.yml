# Stock stable-baselines3 PPO on the car track (rl-baselines3-zoo format; see
# scripts/train_sb3.py). Chosen on held-out track seeds 3 and 11 (never on the default
# track 7) with the strict variant (the episode ends at the first step off the road):
# docs/sb3.md, "Stock RL". The same settings serve every state-observation car id, so
# the default --env (lopal/CarTrack-v0) trains as documented.
lopal/CarTrackStrict-v0: &car
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  normalize: true
  n_steps: 512
  batch_size: 256
  gamma: 0.995
  gae_lambda: 0.95
  n_epochs: 10
  ent_coef: 0.005
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs:
    log_std_init: -0.5
    net_arch: [64, 64]
lopal/CarTrack-v0: *car
lopal/CarTrackRandom-v0: *car
