"""Preset of the flat single-policy baseline (the paper's DPPO): PPO on all n*k joints (data, not code)."""

from .runner import ppo_runner

PRESET = {
    "num_envs": 1024,  # parallel worlds
    "processes": 1,  # CPU worker processes stepping the worlds (one per core; Warp's CPU kernels use one thread)
    "update_threads": "auto",  # torch threads of the PPO update on a CPU ("auto": the usable cores, at most 4)
    "iterations": 300,  # PPO iterations (num_envs * num_steps_per_env env steps each)
    "seed": 0,
    "eval_every": 25,  # validation evaluation every N iterations (0 = only at the end)
    "eval_episodes": 1000,  # goals per evaluation (validation while training, held-out test at the end)
    "keep_best": True,  # export the policy of the best validation evaluation (model.pt stays the last)
    "keep_validated": False,  # also write each validated iterate as a policy directory, checkpoints/it_NNNNN/
    "spec": {},  # SnakeSpec overrides: the n-fold snake (default 2 x 6)
    # ReachConfig: the global task, as for the reuse method (the same held-out goals judge both).
    "reach": {},
    "runner": ppo_runner(num_steps_per_env=24, hidden_dims=[256, 256], init_std=0.5),  # rsl-rl OnPolicyRunner
}
