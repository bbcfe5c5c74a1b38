"""Preset of layer 1: the local goal-conditioned reach policy of one grounded fold (data, not code)."""

from .runner import ppo_runner

PRESET = {
    "num_envs": 1024,  # parallel worlds
    "processes": 1,  # CPU worker processes stepping the worlds (one per core; Warp's CPU kernels use one thread)
    "update_threads": "auto",  # torch threads of the PPO update on a CPU ("auto": the usable cores, at most 4)
    "iterations": 300,  # PPO iterations (num_envs * num_steps_per_env env steps each)
    # Partial presets by device kind (train/presets.py with_tiers; --num-envs / --iterations / --set win). On a GPU
    # an iteration costs about the same at 1024, 2048 or 4096 worlds, so 4096 worlds give twice the default's
    # samples in half its iterations. Measured (docs/lab/main_job.md, five float32 training seeds, validation goals,
    # the kept iterate of the 8-fold probe): the kept fold alone 98.6 % mean (one H200) against 97.0 % at 1024 x 300
    # (the same seeds' H100 histories, which an H200 repeats to the digit); seed 0 alone on the H200: layer 1's
    # training 32 s against 76 s. 2048 x 150 on a CPU: docs/lab/main_job.md (not adopted there).
    "on_device": {"cuda": {"num_envs": 4096, "iterations": 150}},
    "seed": 0,
    "eval_every": 25,  # validation evaluation every N iterations (0 = only at the end)
    "eval_episodes": 1000,  # goals per evaluation (validation while training, held-out test at the end)
    "keep_best": True,  # export the policy of the best validation evaluation (model.pt stays the last)
    "keep_validated": False,  # also write each validated iterate as a policy directory, checkpoints/it_NNNNN/
    # 0: validation is the one fold. N >= 2: each validation also runs the policy at theta = 0 on N folds (the global
    # preset's anchors, taper and episode; validation goals) and keep_best keeps the best of *that*: a fold as good
    # alone as another can stack 10 points worse. 8, the fold that serves every n: measured (docs/lab/layer2.md
    # §37-38, every iterate from 100 on judged at theta = 0, picked on one half of 1000 validation goals (500) and
    # judged on the other), five float32 training seeds on an H100, 2 / 3 / 4 / 6 / 8 folds: the 8-fold pick 91.0 /
    # 97.4 / 99.4 / 95.3 / 88.5 %, the 4-fold pick 90.7 / 97.3 / 99.4 / 94.6 / 86.6 %, the 2-fold pick 93.3 / 96.2 /
    # 97.9 / 91.7 / 73.9 %; three float32 seeds on a 2-core CPU, 2 / 4 / 8 folds: the 8-fold pick 92.9 / 98.9 /
    # 93.1 %, the 4-fold pick 92.8 / 99.1 / 83.5 % (its stacks saturate at 97.6-100 % on 4 folds; one seed's 4-fold
    # pick stacked 62 % on 8 folds, its other iterates 80-90 %).
    "stack_validation": 8,
    # The first iteration whose validation runs that probe (the ones before are judged alone; the first probed one
    # replaces them whatever the gate below). 100: the rules above were measured on iterates from 100 on, and no
    # 8-fold pick on record kept an earlier one but the H100's seed 0 (iterate 75: 95.0 % alone on validation against
    # its best 98.4 %); three probes fewer (~1.5 min on two CPU processes). docs/lab/main_job.md.
    "stack_validation_from": 100,
    # goals of that probe: the first N of the validation goals (at most eval_episodes; None: all of them). 500, the
    # half the rules above picked on: an 8-fold probe of 500 goals costs ~28 s on two CPU processes (1000: ~56 s).
    "stack_validation_episodes": 500,
    # An iterate competes on that stack only while its one-fold validation is within this of the best one-fold
    # validation so far [fraction of goals]; None: every iterate does. Measured, not adopted (docs/lab/main_job.md):
    # 0.01 moves one pick of nine runs (CPU float32 seeds 0-2, H100 seeds 0-4), the H100 seed 0's from iterate 75 (95.0 %
    # alone on validation, its best 98.4 %) to 125: held-out alone 96.9 against 93.7 %, but theta = 0 on validation 93.3
    # against 92.4 % on 2 folds and 75.2 against 85.6 % on 8: the stacks, which the pick serves, prefer 75.
    "stack_validation_alone_within": None,
    "spec": {},  # SnakeSpec overrides (n is forced to 1: one standalone fold)
    # ReachConfig overrides. Measured (docs/benchmarks.md): random start poses and a 30 % near-mount goal
    # curriculum lift held-out success from 86 % to 95 %; the failures were folded-back goals near the mount.
    "reach": {"init_q_scale": 0.5, "near_goal_fraction": 0.3},
    # Measured on the servo fold (H200, 4096 worlds, validation goals): [256, 256, 128] 99.3 % after 200
    # iterations against 97.6 % for [128, 128] (docs/lab/layer2.md §12).
    # use_mixed_precision "auto": the update in bfloat16 on a CPU that computes it natively, float32 elsewhere (a GPU
    # included, not yet measured). Measured (docs/lab/main_job.md, this CPU, five training seeds, validation goals):
    # the 2-fold stack at theta = 0 best 95.9 % mean against float32's 93.0 % (ahead on 4 of 5), 1.6x faster beside
    # another run, ~8 % alone.
    "runner": ppo_runner(num_steps_per_env=24, hidden_dims=[256, 256, 128], init_std=0.5,  # rsl-rl OnPolicyRunner
                         use_mixed_precision="auto"),
}
