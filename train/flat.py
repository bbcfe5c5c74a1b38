"""Preset of the flat single-policy baseline (the paper's DPPO): PPO on all n*k joints (data, not code)."""

PRESET = {
    "num_envs": 1024,  # parallel worlds
    "processes": 1,  # CPU worker processes stepping the worlds (one per core; Warp's CPU kernels use one thread)
    "iterations": 300,  # PPO iterations (num_envs * num_steps_per_env env steps each)
    "seed": 0,
    "eval_every": 25,  # validation evaluation every N iterations (0 = only at the end)
    "eval_episodes": 1000,  # goals per evaluation (validation while training, held-out test at the end)
    "keep_best": True,  # export the policy of the best validation evaluation (model.pt stays the last)
    "spec": {},  # SnakeSpec overrides: the n-fold snake (default 2 x 6)
    # ReachConfig: the global task, as for the reuse method (the same held-out goals judge both).
    "reach": {},
    "runner": {  # rsl-rl 5.5.1 OnPolicyRunner configuration
        "num_steps_per_env": 24,
        "save_interval": 50,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": [256, 256],
            "activation": "elu",
            "obs_normalization": True,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 0.5, "std_type": "scalar"},
        },
        "critic": {"class_name": "MLPModel", "hidden_dims": [256, 256], "activation": "elu", "obs_normalization": True},
        "algorithm": {
            "class_name": "PPO",
            "learning_rate": 1.0e-3,
            "schedule": "adaptive",
            "desired_kl": 0.01,
            "entropy_coef": 0.01,
            "num_learning_epochs": 5,
            "num_mini_batches": 4,
            "gamma": 0.99,
            "lam": 0.95,
            "clip_param": 0.2,
            "value_loss_coef": 1.0,
            "max_grad_norm": 1.0,
        },
    },
}
