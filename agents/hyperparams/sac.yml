# SAC hyperparameters for residual RL on PumaImpedance-v0, in the RL Zoo format (keyed by env id).
# Used by `puma-impedance train --algo sac` (which overrides the wrapper's `base` with --base) and by
#   python -m rl_zoo3.train --algo sac --env PumaImpedance-v0 --gym-packages puma_impedance_env \
#       --conf-file agents/hyperparams/sac.yml
# n_timesteps counts agent steps (one agent step = action_repeat env steps; 400 per 4 s episode).
# No monitor_kwargs: the RL Zoo puts its Monitor under env_wrapper (on the 1 kHz env), while
# `puma-impedance train` puts it over the residual wrapper and logs the episode's reward terms.
PumaImpedance-v0:
  n_timesteps: 20000
  policy: agents.policies.ResidualSACPolicy
  env_wrapper:
    - agents.ResidualWrapper:
        base: fs
        scale: 15.0
        action_repeat: 10
  learning_rate: 3.0e-4
  buffer_size: 100000
  batch_size: 256
  learning_starts: 800
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1.0)"
