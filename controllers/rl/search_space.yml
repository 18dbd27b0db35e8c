# Search spaces of psp3-train tune (Optuna), one entry per algorithm; replace it with --search-space FILE.
#
# Each key is a hyperparameter of hyperparams.yml (KEY.SUBKEY for an entry of a mapping such as
# policy_kwargs: the rest of the mapping is the hyperparameter file's) and its distribution:
#   {type: float, low: L, high: H, log: true|false}   (log: sample log-uniformly, L > 0)
#   {type: int, low: L, high: H, log: true|false}
#   {type: categorical, choices: [A, B, ...]}        (choices may be lists, e.g. network sizes)
# Hyperparameters not listed keep their value from the hyperparameter file (or --hyperparams).
# Write floats with a dot before the exponent (1.0e-4): YAML reads 1e-4 as a string.

ppo:
  learning_rate: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  n_epochs: {type: int, low: 3, high: 20}
  batch_size: {type: categorical, choices: [512, 1024, 2048, 4096]}
  gamma: {type: categorical, choices: [0.98, 0.99, 0.995]}
  gae_lambda: {type: float, low: 0.9, high: 0.99}
  clip_range: {type: float, low: 0.1, high: 0.3}
  policy_kwargs.log_std_init: {type: float, low: -2.0, high: 0.0}
  policy_kwargs.net_arch: {type: categorical, choices: [[64, 64], [128, 128]]}

recurrent-ppo:
  learning_rate: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  n_epochs: {type: int, low: 3, high: 20}
  batch_size: {type: categorical, choices: [512, 1024, 2048, 4096]}
  gamma: {type: categorical, choices: [0.98, 0.99, 0.995]}
  policy_kwargs.log_std_init: {type: float, low: -2.0, high: 0.0}
  policy_kwargs.lstm_hidden_size: {type: categorical, choices: [32, 64, 128]}

sac:
  learning_rate: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  gamma: {type: categorical, choices: [0.98, 0.99, 0.995]}
  tau: {type: float, low: 0.001, high: 0.02, log: true}
  gradient_steps: {type: int, low: 1, high: 8, log: true}
  policy_kwargs.net_arch: {type: categorical, choices: [[64, 64], [256, 256]]}

td3:
  learning_rate: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  gamma: {type: categorical, choices: [0.98, 0.99, 0.995]}
  gradient_steps: {type: int, low: 1, high: 8, log: true}
  noise_std: {type: float, low: 0.05, high: 0.3}
  policy_kwargs.net_arch: {type: categorical, choices: [[64, 64], [400, 300]]}

tqc:
  learning_rate: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  gamma: {type: categorical, choices: [0.98, 0.99, 0.995]}
  gradient_steps: {type: int, low: 1, high: 8, log: true}
  top_quantiles_to_drop_per_net: {type: int, low: 0, high: 5}
  policy_kwargs.net_arch: {type: categorical, choices: [[64, 64], [256, 256]]}

crossq:
  learning_rate: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  gamma: {type: categorical, choices: [0.98, 0.99, 0.995]}
  gradient_steps: {type: int, low: 1, high: 8, log: true}
  policy_kwargs.net_arch: {type: categorical, choices: [{pi: [256, 256], qf: [512, 512]}, {pi: [64, 64], qf: [256, 256]}]}
