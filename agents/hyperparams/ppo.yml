# PPO hyperparameters for residual RL on PumaImpedance-v0, in the RL Zoo format (keyed by env id).
# Used by `puma-impedance train --algo ppo` (which overrides the wrapper's `base` with --base) and by
#   python -m rl_zoo3.train --algo ppo --env PumaImpedance-v0 --gym-packages puma_impedance_env \
#       --conf-file agents/hyperparams/ppo.yml
# n_timesteps counts agent steps (one agent step = action_repeat env steps; 400 per 4 s episode).
# No monitor_kwargs: the RL Zoo puts its Monitor under env_wrapper (on the 1 kHz env), while
# `puma-impedance train` puts it over the residual wrapper and logs the episode's reward terms.
PumaImpedance-v0:
  n_timesteps: 200000
  policy: agents.policies.ResidualActorCriticPolicy
  n_envs: 1
  env_wrapper:
    - agents.ResidualWrapper:
        base: fs
        scale: 15.0
        action_repeat: 10
  n_steps: 2000
  batch_size: 100
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
