# Default hyperparameters of psp3-train, one entry per algorithm (rl-baselines3-zoo style).
# Override any key from the command line: psp3-train --hyperparams learning_rate=1e-3 batch_size=128
#
# Keys handled by psp3-train itself:
#   n_timesteps   policy steps to train for (one per control period, 10 ms by default)
#   n_envs        copies of the task stepped together (one TrackingVecEnv, one compiled call per 1 ms)
#   normalize     VecNormalize keyword arguments, true (its defaults) or false (no normalisation)
#   noise_type    off-policy exploration noise: normal or ornstein-uhlenbeck (TD3); noise_std its std
# Every other key goes to the algorithm's constructor (policy_kwargs as a mapping).
# Rewards are normalised for every algorithm: returns range from tens (good tracking) to about
# 1e5 (an early crash: the crash penalty of TrackingVecEnv), too wide for unscaled critic targets.
# Write floats with a dot before the exponent (3.0e-4): YAML reads 3e-4 as a string.

sac:
  # gradient_steps 1: the best of 1, 2, 4, 8 in a psp3-train tune grid at 480 s of training per trial
  # on the default task (docs/rl.md, "SB3-contrib"); the other values are starting points, not tuned
  n_timesteps: 200000
  n_envs: 8
  normalize: {norm_obs: true, norm_reward: true}
  policy: MlpPolicy
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: {net_arch: [256, 256]}

td3:
  # gradient_steps 8: the best of 1, 2, 4, 8 in a grid at 480 s per trial, as for SAC (docs/rl.md)
  n_timesteps: 200000
  n_envs: 8
  normalize: {norm_obs: true, norm_reward: true}
  noise_type: normal
  noise_std: 0.1
  policy: MlpPolicy
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  gradient_steps: 8
  policy_kwargs: {net_arch: [400, 300]}

ppo:
  # the default psp3-train run (PD + gravity base, drawn paths), chosen by `psp3-train tune` (8 trials
  # at 1.5 M steps, best trial 2 rounded; docs/rl.md, "Tune"): 3 M policy steps, 9 minutes on 2 cores
  n_timesteps: 3000000
  n_envs: 128
  normalize: {norm_obs: true, norm_reward: true}
  policy: MlpPolicy
  n_steps: 256
  batch_size: 4096
  n_epochs: 4
  learning_rate: 1.3e-4
  gamma: 0.98
  gae_lambda: 0.97
  clip_range: 0.12
  ent_coef: 0.0
  policy_kwargs: {net_arch: [128, 128], log_std_init: -0.72}

recurrent-ppo:
  # SB3-contrib's RecurrentPPO: PPO's default task settings with an LSTM (64 units) before the
  # 64x64 heads; the LSTM state is reset per episode in training and in rl:PATH (RLController).
  n_timesteps: 4000000
  n_envs: 64
  normalize: {norm_obs: true, norm_reward: true}
  policy: MlpLstmPolicy
  n_steps: 256
  batch_size: 2048
  n_epochs: 10
  learning_rate: 1.0e-3
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0, lstm_hidden_size: 64}

tqc:
  # SB3-contrib's TQC (truncated quantile critics). gradient_steps 1: the best of 1, 2, 4, 8 in a
  # psp3-train tune grid at 480 s of training per trial on the default task (docs/rl.md, "SB3-contrib");
  # the other values are starting points, not tuned
  n_timesteps: 200000
  n_envs: 8
  normalize: {norm_obs: true, norm_reward: true}
  policy: MlpPolicy
  learning_rate: 7.3e-4
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  top_quantiles_to_drop_per_net: 2
  policy_kwargs: {net_arch: [256, 256], n_critics: 2}

crossq:
  # SB3-contrib's CrossQ (batch-normalised critics, no target network). gradient_steps 4: the best
  # of 1, 2, 4, 8 in a grid at 480 s per trial, as for TQC (docs/rl.md, "SB3-contrib")
  n_timesteps: 200000
  n_envs: 8
  normalize: {norm_obs: true, norm_reward: true}
  policy: MlpPolicy
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  gradient_steps: 4
  policy_kwargs: {net_arch: {pi: [256, 256], qf: [512, 512]}}
