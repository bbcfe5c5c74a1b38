"""Layer 1 chooses its checkpoint by the θ = 0 stack (the local preset's ``stack_validation``)."""

import json
import os

import pytest

from modsnake_warp.validate import ConfigError

#: (iteration, one-fold validation, 8-fold stack at θ = 0) of the H100's training seed 0
#: (docs/pipeline/local_metrics_2026-12-23_cuda_h100_8fold_seed0.json) and of the CPU's (README's fresh clone,
#: docs/pipeline/local_metrics_2026-12-23_fresh_clone_7c067b7.json)
GPU0_ROWS = [(25, .224, .048), (50, .866, .354), (75, .95, .854), (100, .964, .736), (125, .976, .754),
             (150, .974, .614), (175, .981, .634), (200, .979, .556), (225, .984, .712), (250, .981, .696),
             (275, .981, .65), (300, .98, .712)]
CPU0_ROWS = [(25, .143, .024), (50, .909, .624), (75, .966, .906), (100, .971, .886), (125, .965, .684),
             (150, .968, .93), (175, .973, .798), (200, .975, .874), (225, .976, .936), (250, .973, .916),
             (275, .974, .878), (300, .97, .834)]


def kept(history: list[dict], within: float | None = None) -> int:
    """The iteration whose weights keep_best holds after ``history`` (train.run_dir.kept_entry; one must be)."""
    from modsnake_warp.train.run_dir import kept_entry

    entry = kept_entry(history, within)
    assert entry is not None
    return entry["iteration"]


TINY = {"num_envs": 16, "eval_every": 1, "eval_episodes": 16, "stack_validation_from": 0}  # every validation probed


@pytest.mark.parametrize("stack_episodes, goals", [(None, 16), (8, 8), (64, 16)])
def test_stack_validation_keeps_the_checkpoint_that_stacks_best(tmp_path, monkeypatch, stack_episodes, goals):
    """The stack's success is rigged so that iteration 2 of 3 stacks best (the one-fold validation is 0 % at every
    iteration): that iteration must be exported, and the stack it was judged on must be the exported policy's
    θ = 0 episodes on the 2-fold snake, recomputed here with a ReuseEnv of its own on the first
    ``stack_validation_episodes`` validation goals (all 16 for None, at most eval_episodes)."""
    import torch

    from modsnake_warp.envs import ReachConfig, ReuseConfig, ReuseEnv
    from modsnake_warp.envs.stack_probe import StackProbe
    from modsnake_warp.evaluate import VALIDATION_SEED, run_episodes
    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.train.driver import resolve_preset, train_local

    rigged = iter([0.1, 0.9, 0.5])
    real = StackProbe.__call__

    def call(self, actor):
        return {**real(self, actor), "success_rate": next(rigged)}

    monkeypatch.setattr(StackProbe, "__call__", call)
    out = str(tmp_path / "local")
    over = {**TINY, "stack_validation": 2, "stack_validation_episodes": stack_episodes}
    m = train_local(out, overrides=over, iterations=3, quiet=True)
    assert m["selected_iteration"] == 2 and m["selected_by"] == "stack_validation (2 folds)"
    assert [h["stack_success_rate"] for h in m["history"]] == [0.1, 0.9, 0.5]
    assert json.load(open(os.path.join(out, "metrics.json")))["selected_iteration"] == 2

    local = load_policy_dir(out)
    glob = resolve_preset("global", {})
    env = ReuseEnv(local.spec.replace(n=2), local, ReachConfig.from_dict(glob["reach"]).held_out(),
                   ReuseConfig.from_dict(glob["reuse"]), goals, "cpu", seed=VALIDATION_SEED)
    want = run_episodes(env, lambda obs: torch.zeros(env.num_envs, env.num_actions))
    got = m["history"][1]["stack_mean_final_distance_m"]
    assert got == pytest.approx(want["mean_final_distance_m"], rel=1e-6)
    assert m["history"][0]["stack_mean_final_distance_m"] != pytest.approx(got, rel=1e-6)  # another policy


def test_with_it_off_validation_is_the_one_fold(tmp_path):
    from modsnake_warp.train.driver import train_local

    m = train_local(str(tmp_path / "l"), overrides={**TINY, "stack_validation": 0}, iterations=2, quiet=True)
    assert m["selected_by"] == "validation"
    assert all("stack_success_rate" not in h for h in m["history"])


def test_stack_validation_refuses_what_it_cannot_run(tmp_path):
    from modsnake_warp.train.driver import train_global, train_local

    with pytest.raises(ConfigError, match=r"preset.stack_validation: got 65, allowed: an integer in \[0, 64\]"):
        train_local(str(tmp_path / "a"), overrides={**TINY, "stack_validation": 65}, iterations=1, quiet=True)
    with pytest.raises(ConfigError, match=r"preset.stack_validation_episodes: got 0, allowed: an integer in "
                                          r"\[1, 1048576\] or null"):
        train_local(str(tmp_path / "c"), overrides={**TINY, "stack_validation_episodes": 0}, iterations=1, quiet=True)
    with pytest.raises(ConfigError, match=r"preset: unknown key 'stack_validation'"):
        train_global(str(tmp_path / "b"), str(tmp_path / "a"), overrides={"stack_validation": 2}, quiet=True)


def test_the_probe_of_an_absolute_action_fold_runs_it_without_the_taper():
    """The global task's taper would pull an absolute fold's targets to mid-range (ReuseEnv refuses it): the probe,
    which compare's layer-1 curve and layer 1's selection share, judges such a fold as a ReuseEnv without it does."""
    import torch

    from modsnake_warp import SnakeSpec
    from modsnake_warp.envs import ReachConfig, ReuseConfig, ReuseEnv
    from modsnake_warp.envs.local_policy import RandomLocal
    from modsnake_warp.envs.stack_probe import StackProbe
    from modsnake_warp.evaluate import VALIDATION_SEED, run_episodes

    torch.manual_seed(0)
    spec, task = SnakeSpec(n=2), ReachConfig(episode_s=0.2)
    fold = RandomLocal(spec, "cpu", hidden_dims=[8], reach=ReachConfig(action_mode="absolute"))
    with pytest.raises(ConfigError, match="ReuseConfig.taper"):
        ReuseEnv(spec, fold, task.held_out(), ReuseConfig(taper=0.2), 8, "cpu", seed=VALIDATION_SEED)
    got = StackProbe(spec, fold.reach, task, ReuseConfig(taper=0.2), 8, "cpu", seed=VALIDATION_SEED).judge(fold.policy)
    env = ReuseEnv(spec, fold, task.held_out(), ReuseConfig(taper=0.0), 8, "cpu", seed=VALIDATION_SEED)
    want = run_episodes(env, lambda obs: torch.zeros(env.num_envs, env.num_actions))
    assert got["mean_final_distance_m"] == pytest.approx(want["mean_final_distance_m"], rel=1e-6)


def test_a_stack_probe_on_two_processes_judges_the_live_actor_as_one_process_does():
    """The probe's worlds over two CPU workers, the in-training actor sent to them: the same goals' final distances
    (to float rounding of the fold's batched inference) and success as the probe of one process, for two
    different actors in a row (the second replaces the first in the workers)."""
    import torch

    from modsnake_warp import SnakeSpec
    from modsnake_warp.envs import LocalReachEnv, ReachConfig
    from modsnake_warp.train.driver import stack_probe
    from modsnake_warp.train.ppo import PPOTrainer
    from modsnake_warp.train.presets import load_preset

    fold, reach = SnakeSpec(n=1), ReachConfig()
    one = stack_probe(fold, reach, 2, 6, "cpu")
    two = stack_probe(fold, reach, 2, 6, "cpu", processes=2)
    try:
        for seed in (0, 1):
            torch.manual_seed(seed)
            actor = PPOTrainer(LocalReachEnv(fold, num_envs=2), load_preset("local")["runner"]).policy()
            with torch.no_grad():
                for p in actor.parameters():
                    p.add_(0.3 * torch.randn_like(p))  # an actor that moves the arm, unlike a fresh one
            from tensordict import TensorDict

            x = torch.randn(4, 30)  # a forward pass with autograd on, as PPO's update leaves the live model
            actor(TensorDict({"policy": x}, batch_size=[4]), stochastic_output=True)
            a, b = one(actor), two(actor)
            torch.testing.assert_close(torch.tensor(b["final_distance_m"]), torch.tensor(a["final_distance_m"]),
                                       atol=1e-5, rtol=0)
            assert a["success_rate"] == b["success_rate"]
            if seed == 0:
                first = a["final_distance_m"]
        assert first != a["final_distance_m"]  # the second actor was judged, not the first again
    finally:
        two.close()


def test_evaluations_split_over_processes_on_a_cpu_for_large_goal_sets_only(monkeypatch):
    from modsnake_warp.train import presets

    monkeypatch.setattr(presets, "usable_cores", lambda: 8)
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    p = {"processes": 1, "eval_episodes": 1000}
    assert presets.eval_processes(p, "cpu") == presets.AUTO_PROCESSES == 2
    assert presets.eval_processes({**p, "processes": 4}, "cpu") == 4  # the training env's count, if more
    assert presets.eval_processes(p, "cuda:0") == 1
    assert presets.eval_processes({**p, "eval_episodes": presets.SPLIT_EVAL_MIN_EPISODES - 1}, "cpu") == 1
    monkeypatch.setattr(presets, "usable_cores", lambda: 1)
    assert presets.eval_processes(p, "cpu") == 1
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setattr(presets, "usable_cores", lambda: 8)
    assert presets.eval_processes(p, "cpu") == 1


def test_a_layer1_run_validates_on_two_processes_end_to_end(tmp_path):
    """A run whose evaluations are large enough to split (SPLIT_EVAL_MIN_EPISODES goals) trains, validates its fold
    and its stack on two CPU workers with the live actor of each iteration, and finishes."""
    from modsnake_warp.train.driver import train_local
    from modsnake_warp.train.presets import SPLIT_EVAL_MIN_EPISODES, eval_processes

    over = {"num_envs": 8, "eval_every": 1, "eval_episodes": SPLIT_EVAL_MIN_EPISODES, "stack_validation": 2,
            "stack_validation_from": 0}
    assert eval_processes({**over, "processes": 1}, "cpu") == 2 or os.cpu_count() == 1
    m = train_local(str(tmp_path / "l"), overrides=over, iterations=2, quiet=True)
    assert [h["iteration"] for h in m["history"]] == [1, 2]
    assert all(0.0 <= h["stack_success_rate"] <= 1.0 for h in m["history"])
    assert m["eval_episodes"] == SPLIT_EVAL_MIN_EPISODES


def test_a_layer1_run_saved_before_stack_validation_episodes_resumes_as_it_probed():
    """A saved layer-1 preset without the key probed every validation goal (None); other stages never had it."""
    from modsnake_warp.train.run_dir import _trained_with

    assert _trained_with({"preset": {"stack_validation": 4}})["stack_validation_episodes"] is None
    assert _trained_with({"preset": {"stack_validation": 8, "stack_validation_episodes": 500}})[
        "stack_validation_episodes"] == 500
    assert "stack_validation_episodes" not in _trained_with({"preset": {"iterations": 3}})


def rig_validations(monkeypatch, alone: list[float], stacks: list[float]) -> list[int]:
    """Make layer 1's one-fold validations return ``alone`` and its stack probes ``stacks``, in order (the real
    episodes still run); returns the list each probe call appends to."""
    import modsnake_warp.train.driver as driver
    from modsnake_warp.envs.stack_probe import StackProbe
    from modsnake_warp.evaluate import VALIDATION_SEED

    alone_it, stacks_it, probed = iter(alone), iter(stacks), []
    real_probe, real_run = StackProbe.__call__, driver.run_episodes

    def probe(self, actor):
        probed.append(len(probed))
        return {**real_probe(self, actor), "success_rate": next(stacks_it)}

    def run(env, act):
        res = real_run(env, act)
        if getattr(env, "seed", None) == VALIDATION_SEED:
            res["success_rate"] = next(alone_it)
        return res

    monkeypatch.setattr(StackProbe, "__call__", probe)
    monkeypatch.setattr(driver, "run_episodes", run)
    return probed


def test_the_stack_ranks_only_folds_as_good_alone(tmp_path, monkeypatch):
    """stack_validation_alone_within: iteration 1 stacks best (0.9) but is 15 points worse alone than iteration 2
    (0.80 against 0.95), so a gate of 0.01 drops it when iteration 2 validates and keeps 2, though 2 stacks worse;
    iteration 3 is as good alone (0.955) and stacks worse still (0.4): 2 stays. Without the gate: 1."""
    from modsnake_warp.train.driver import train_local

    for within, want in ((0.01, 2), (None, 1)):
        rig_validations(monkeypatch, [0.80, 0.95, 0.955], [0.9, 0.5, 0.4])
        out = str(tmp_path / f"gate_{within}")
        over = {**TINY, "stack_validation": 2, "stack_validation_alone_within": within}
        m = train_local(out, overrides=over, iterations=3, quiet=True)
        monkeypatch.undo()
        assert [h["success_rate"] for h in m["history"]] == [0.80, 0.95, 0.955]
        assert m["selected_iteration"] == want, within
        assert json.load(open(os.path.join(out, "config.json")))["preset"]["stack_validation_alone_within"] == within


def test_kept_entry_on_the_gpu_seed_whose_probe_kept_an_early_fold():
    """The one-fold and 8-fold validations of the H100's training seed 0 (docs/pipeline/
    local_metrics_2026-12-23_cuda_h100_8fold_seed0.json): the stack alone keeps iterate 75 (85.4 %, 95.0 % alone);
    with the 1-point gate 75 drops out when 100 validates 96.4 % alone, 100 drops out at 125 (97.6 %), and 125 is
    never beaten by a fold within a point of the best alone (by hand, below). The CPU seed 0's run keeps 225 both
    ways (its 150 and 225 are as good alone as its best)."""
    from modsnake_warp.train.run_dir import kept_entry

    def hist(rows):
        return [{"iteration": i, "success_rate": a, "stack_success_rate": s} for i, a, s in rows]

    gpu0 = hist(GPU0_ROWS)
    cpu0 = hist(CPU0_ROWS)
    assert kept(gpu0) == 75 and kept(gpu0, 0.01) == 125
    assert kept(cpu0) == 225 and kept(cpu0, 0.01) == 225
    # the boundary is inclusive: 0.974 is within 0.01 of 0.984 (floats that are not exact)
    edge = hist([(1, .974, .9), (2, .984, .1)])
    assert kept(edge, 0.01) == 1 and kept(edge, 0.0099) == 2
    assert kept_entry([]) is None


def test_stack_validation_alone_within_refuses_what_is_not_a_fraction(tmp_path):
    from modsnake_warp.train.driver import train_local

    for bad in (1.5, -0.1, True, "x"):
        with pytest.raises(ConfigError, match=r"preset.stack_validation_alone_within: got .*, allowed: a number in "
                                              r"\[0, 1\] \(a fraction of the validation goals\) or null"):
            train_local(str(tmp_path / "a"), overrides={**TINY, "stack_validation_alone_within": bad}, iterations=1,
                        quiet=True)


def test_the_probe_starts_at_stack_validation_from(tmp_path, monkeypatch):
    """With ``stack_validation_from = 2`` iteration 1 is judged alone (no probe runs: the rigged probe is called for
    iterations 2 and 3 only) and loses to the probed ones though it is best alone; of 2 and 3 the better stack (3)
    is kept. With the first probe after the run's end (5) no probe runs and the best one fold (1) is kept, and
    metrics.json says it was chosen by validation."""
    from modsnake_warp.train.driver import train_local

    for start, want, probes in ((2, 3, [2, 3]), (5, 1, [])):
        probed = rig_validations(monkeypatch, [0.9, 0.5, 0.6], [0.3, 0.7])
        m = train_local(str(tmp_path / f"from_{start}"), overrides={**TINY, "stack_validation": 2,
                                                                     "stack_validation_from": start},
                        iterations=3, quiet=True)
        monkeypatch.undo()
        assert [h["iteration"] for h in m["history"] if "stack_success_rate" in h] == probes, start
        assert len(probed) == len(probes)
        assert m["selected_iteration"] == want, start
        if probes:
            assert m["selected_by"] == "stack_validation (2 folds, from iteration 2)"
        else:
            assert m["selected_by"].startswith("validation (no stack probe before stack_validation_from")


def test_kept_entry_with_the_probe_from_iteration_100():
    """The default's first probe at 100 on the H100 seed 0's validations (docs/pipeline/
    local_metrics_2026-12-23_cuda_h100_8fold_seed0.json, iterates 25-75 then unprobed): 75 (85.4 % on 8 folds)
    is not there to be kept; of 100-300 the best 8-fold stack is 125 (75.4 %, by hand). The CPU seed 0's run keeps
    225 as before. Before any probe, the best fold alone is kept, and the first probed entry replaces it whatever
    its score."""

    def hist(rows, start=100):
        return [{"iteration": i, "success_rate": a, **({"stack_success_rate": s} if i >= start else {})}
                for i, a, s in rows]

    gpu0 = hist(GPU0_ROWS)
    cpu0 = hist(CPU0_ROWS)
    assert kept(gpu0) == 125 and kept(cpu0) == 225
    assert kept(gpu0[:3]) == 75  # alone: 95.0 % is the best fold so far
    assert kept(gpu0[:4]) == 100  # the first probed entry
    low = hist([(1, .99, 0.0), (2, .5, .01)], start=2)
    assert kept(low) == 2 and kept(low, 0.6) == 2
    # with the one-fold gate too: the first probed entry replaces the unprobed one though it is 49 points behind
    # alone; a later probed one within the gate of the best fold alone (0.985) replaces it, one outside does not
    assert kept(low, 0.01) == 2
    assert kept([*low, {"iteration": 3, "success_rate": .985, "stack_success_rate": .005}], 0.01) == 3
    assert kept([*low, {"iteration": 3, "success_rate": .6, "stack_success_rate": .9}], 0.01) == 2


def test_stack_validation_from_refuses_what_is_not_an_iteration(tmp_path):
    from modsnake_warp.train.driver import train_local
    from modsnake_warp.train.run_dir import _trained_with

    for bad in (-1, 1.5, True, "x"):
        with pytest.raises(ConfigError, match=r"preset.stack_validation_from: got .*, allowed: an integer in "
                                              r"\[0, 10000000\]"):
            train_local(str(tmp_path / "a"), overrides={**TINY, "stack_validation_from": bad}, iterations=1,
                        quiet=True)
    # a layer-1 run saved before the key probed from its first validation: a resume compares against 0
    assert _trained_with({"preset": {"stack_validation": 8}})["stack_validation_from"] == 0
    assert _trained_with({"preset": {"stack_validation": 8, "stack_validation_from": 100}})[
        "stack_validation_from"] == 100
