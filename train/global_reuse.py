"""Preset of layer 2: the global theta policy over the frozen local policy on every fold (data, not code)."""

from .runner import ppo_runner

PRESET = {
    # Parallel worlds (each an n-fold snake). 1024 since theta acts every control step (reuse.decimation 1):
    # the same physics per iteration as 256 worlds x 5 control steps, and 4x the samples per PPO update.
    "num_envs": 1024,
    "processes": 1,  # CPU worker processes stepping the worlds (one per core; Warp's CPU kernels use one thread)
    "update_threads": "auto",  # torch threads of the PPO update on a CPU ("auto": the usable cores, at most 4)
    "iterations": 150,  # PPO iterations (ik_local + sub-goal, 2 folds, validation: 93.1 % at 25, 93.5 % at 125 of 150;
    #                     the elbow anchor needed 300 for 93.0 %: docs/lab/layer2.md §17)
    "seed": 0,
    "eval_every": 25,  # validation evaluation every N iterations (0 = only at the end)
    "eval_episodes": 1000,  # goals per evaluation (validation while training, held-out test at the end)
    "keep_best": True,  # export the policy of the best validation evaluation (model.pt stays the last)
    # Validate the starting policy too (iteration 0: theta = 0, the zero-initialised output, is the anchors' prior),
    # so keep_best returns it where training does not beat it on validation: with 2 s per fold theta = 0 is at
    # 96-99 % and training falls below it (validation goals, 8 folds: 95.9 % at iteration 0, 48.1 % at 50;
    # 4 folds: 99.6 %, then 97.7-99.4 %; docs/lab/layer2.md §21).
    "eval_start": True,
    # A fold-shared layer-2 run (runner.actor/critic.class_name FoldSharedMLPModel) to start from, of any n (e.g.
    # trained on 4 folds, fine-tuned on 8): its networks, normalizers and per-fold action std; None = from scratch.
    "init_from": None,
    "spec": {},  # SnakeSpec overrides: n folds (default 2); the fold geometry must match the local policy's
    "reach": {},  # ReachConfig of the global task (episode, success threshold, reward weights)
    # ReuseConfig: theta mode, anchor, scales, decimation, local-terms weight. theta on the last fold only: with a
    # sub-goal noise on every fold the stochastic policy fails where the deterministic one succeeds (8 folds: 8-34 %
    # of training episodes against 96 %) and PPO drifts from the prior (validation goals, 2 s per fold: 8 folds
    # 96.0 % at 50 iterations against 48.1 % with theta on every fold; 6 folds 96.3-98.0 % against 91.0-92.1 %;
    # 2 folds 96.5-97.1 % against 96.1-97.3 %; docs/lab/layer2.md §22). 0 = theta on every fold.
    "reuse": {"theta_folds": 1},
    "runner": ppo_runner(  # rsl-rl OnPolicyRunner
        num_steps_per_env=16,  # global steps (each = reuse.decimation control steps)
        # theta = 0 is the anchors' prior (ik_local: 92 / 89 % on 2 / 4 folds at theta = 0, docs §17): start the
        # policy there, and explore little (chosen with the old split / elbow anchors: theta noise of std 0.05
        # alone took the split prior from 62 % to 35 %; not re-chosen for ik_local).
        zero_init_actor_output=True,
        init_std=0.05,
        hidden_dims=[256, 256],
        # Measured: adaptive KL at 1e-3 peaked at 91 % held-out after 4.6M steps, then collapsed to 61-71 %;
        # a fixed 3e-4 climbs steadily (docs/benchmarks.md).
        learning_rate=3.0e-4,
        schedule="fixed",
        entropy_coef=0.0,
    ),
}
