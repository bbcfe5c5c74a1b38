"""Preset of layer 2: the global theta policy over the frozen local policy on every fold (data, not code)."""

from .runner import ppo_runner

PRESET = {
    # Parallel worlds (each an n-fold snake): 1024 x 8 global steps x 25 control steps = 205k control steps and 8192
    # theta samples per iteration (from 8 folds on 4 x 50 and 4096: from_folds below).
    "num_envs": 1024,
    # CPU worker processes stepping the worlds (one per core; Warp's CPU kernels use one thread). "auto": the usable
    # cores, at most 2 (1 on a GPU and under torchrun), resolved when a run starts. Measured (docs/lab/main_job.md,
    # 2 CPU cores, 2 folds, 10 iterations): 2 processes train 1.61x faster than 1 (35.8 against 57.5 s); layer 2's
    # collection is nearly all of its iteration (physics, the frozen fold's inference, the plan), unlike layer 1's.
    "processes": "auto",
    "update_threads": "auto",  # torch threads of the PPO update on a CPU ("auto": the usable cores, at most 4)
    "iterations": 60,  # PPO iterations of the detour theta (4 s of each world per iteration): 2 folds, validation,
    #                    three layer-2 seeds: best at 60 / 50 / 30 with the 1 s hold, every evaluation from 20 on
    #                    above theta = 0 (docs/lab/layer2.md §27); the 0.5 s hold's curves still rise at 60 (§41)
    "seed": 0,
    "eval_every": 10,  # validation evaluation every N iterations (0 = only at the end)
    "eval_episodes": 1000,  # goals per evaluation (validation while training, held-out test at the end)
    "keep_best": True,  # export the policy of the best validation evaluation (model.pt stays the last)
    "keep_validated": False,  # also write each validated iterate as a policy directory, checkpoints/it_NNNNN/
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
    # ReuseConfig: theta mode, anchor, scales, decimation, local-terms weight. A theta that detours (docs/lab/layer2.md
    # §27-30): on every fold of 2 and 3 folds, on the last fold only from 4 folds on (theta_last_from 4), held 0.5 s
    # below 8 folds and 1 s from 8 on (decimation 25 / 50 control steps, from_folds below: an episode must be a whole
    # number of holds), acting in the first 3/4 of each episode, the plan alone in the last quarter. The misses of
    # theta = 0 are stuck approaches that a detour, then the plan, unsticks (benchmarks/theta_oracle.py, 2 folds,
    # validation goals: 27 of 27; a steady offset on both folds none). Chosen on validation (2 folds over the
    # pipeline's seed-0 fold, three layer-2 seeds, 1 s hold: kept iterates 98.5-99.4 % against theta = 0's 97.3 % and
    # the earlier default's (theta on the last fold every control step) best 97.8 %). Where training does not beat
    # theta = 0 on validation keep_best returns theta = 0 (4 folds). Which folds (validation, the kept iterate, over
    # the pipeline's fold): 2 folds every fold 98.5-99.4 % (seeds 0-2) against the last fold's 98.4 % (seed 0); 3
    # folds 98.7-99.1 % against 98.3-98.6 % (seeds 0-2); 6 folds the last fold 99.8 / 99.8 % (seeds 0-1) against every
    # fold's 96.8 / 96.6 %, 8 folds 93.6 / 96.4 % (seeds 0-1) against 90.6 % (seed 0; every fold's 18 theta numbers
    # search 6x wider than the 3 the misses need: the 6-fold oracle, §29); 4 folds keep theta = 0 either way (the last
    # fold's best 99.6 %, every fold's 95-97 %, theta = 0 99.8 %). The hold (docs/lab/layer2.md §41-42, validation,
    # layer-2 seeds 0-2, mean over iterations 10-60, 0.5 s against 1 s): 2 folds 99.3-99.5 against 98.3-98.5 % (CPU),
    # 3 folds 99.0-99.1 against 98.0-98.5 % (CPU), 6 folds 99.5-99.7 against 99.2-99.8 % (GPU), 8 folds 96.0-96.9 against
    # 96.8-97.2 % (GPU; kept iterates 97.0-98.2 against 98.0-99.1 %): 8 folds keep the 1 s hold; 5 and 7 folds (CPU,
    # one seed each: 99.8 against 99.7 %, 98.9 against 99.1 %) show no difference and take 0.5 s.
    "reuse": {"theta_folds": 0, "theta_last_from": 4, "decimation": 25, "theta_until": 0.75},
    # Partial presets for runs of at least N folds (train/presets.py with_fold_tiers; an explicit --set wins): 8 folds
    # and more hold theta 1 s, with 4 global steps so that an iteration stays 200 control steps per world.
    "from_folds": {"8": {"reuse": {"decimation": 50}, "runner": {"num_steps_per_env": 4}}},
    "runner": ppo_runner(  # rsl-rl OnPolicyRunner
        num_steps_per_env=8,  # global steps (each = reuse.decimation control steps): one 2-fold episode per iteration
        # theta = 0 is the anchors' prior: start the policy there. The noise must be wide enough to try a detour of
        # a few cm (init_std 0.3: 4.5 cm of sub-goal); 0.5 wrecks more episodes than it explores (2 folds, validation,
        # the kept iterate: 98.5-99.4 % over three seeds at 0.3, 98.2 % at 0.5; docs/lab/layer2.md §27). The earlier
        # default's 0.05 (theta every control step) stayed at theta = 0's level.
        zero_init_actor_output=True,
        init_std=0.3,
        hidden_dims=[256, 256],
        # Measured: adaptive KL at 1e-3 peaked at 91 % held-out after 4.6M steps, then collapsed to 61-71 %;
        # a fixed 3e-4 climbs steadily (docs/benchmarks.md).
        learning_rate=3.0e-4,
        schedule="fixed",
        entropy_coef=0.0,
    ),
}
