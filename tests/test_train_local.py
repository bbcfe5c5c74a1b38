"""Layer-1 training: a short run measurably improves, and `modsnake train/eval` write and check their files."""

import json
import os
import subprocess
import sys

import pytest
import torch

from modsnake_warp import SnakeSpec
from modsnake_warp.cli import main
from modsnake_warp.envs import LocalReachEnv, ReachConfig
from modsnake_warp.evaluate import HELD_OUT_SEED, run_episodes
from modsnake_warp.train.ppo import PPOTrainer
from modsnake_warp.train.presets import load_preset

TINY = ["--num-envs", "16", "--iterations", "2", "--set", "eval_episodes=16", "--set", "eval_every=1"]


def test_short_training_improves_on_the_same_held_out_goals():
    torch.manual_seed(0)
    preset = load_preset("local")
    reach = ReachConfig.from_dict(preset["reach"])
    env = LocalReachEnv(SnakeSpec(), reach, num_envs=512, seed=0)
    held_out = LocalReachEnv(SnakeSpec(), reach.held_out(), num_envs=200, seed=HELD_OUT_SEED)
    trainer = PPOTrainer(env, preset["runner"])
    act = lambda obs: trainer.policy()(obs)  # noqa: E731
    before = run_episodes(held_out, act)
    trainer.learn(40)
    after = run_episodes(held_out, act)
    print("before", before["mean_final_distance_m"], before["success_rate"],
          "after", after["mean_final_distance_m"], after["success_rate"])
    assert after["mean_final_distance_m"] < 0.7 * before["mean_final_distance_m"]
    assert after["success_rate"] >= before["success_rate"] + 0.02


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("local"))
    assert main(["train", "local", "--out", out, *TINY]) == 0
    return out


def test_train_writes_outputs(trained):
    for name in ("model.pt", "policy.pt", "spec.json", "config.json", "metrics.json"):
        assert os.path.isfile(os.path.join(trained, name)), name
    m = json.load(open(os.path.join(trained, "metrics.json")))
    assert m["env_steps"] == 2 * 16 * 24 and m["iterations"] == 2 and 0.0 <= m["success_rate"] <= 1.0
    assert len(m["history"]) == 2 and m["train_wall_s"] > 0
    assert SnakeSpec.from_dict(json.load(open(os.path.join(trained, "spec.json")))).n == 1
    assert any(f.startswith("events") for f in os.listdir(os.path.join(trained, "tb")))


def test_torchscript_policy_loads_with_torch_alone_and_matches_actor(trained):
    code = (
        "import sys, torch; m = torch.jit.load(sys.argv[1]); x = torch.linspace(-1, 1, 60).view(2, 30);"
        "print(m(x).tolist()); assert not any(k.startswith(('modsnake_warp', 'rsl_rl', 'warp')) for k in sys.modules)"
    )
    run = subprocess.run([sys.executable, "-c", code, os.path.join(trained, "policy.pt")], capture_output=True,
                         text=True, cwd="/")
    assert run.returncode == 0, run.stderr[-1500:]
    from_script = torch.tensor(json.loads(run.stdout))
    env = LocalReachEnv(SnakeSpec(), num_envs=2)
    trainer = PPOTrainer(env, load_preset("local")["runner"])
    trainer.load(os.path.join(trained, "model_best.pt"))  # policy.pt is the best validated checkpoint
    from tensordict import TensorDict

    x = torch.linspace(-1, 1, 60).view(2, 30)
    want = trainer.policy()(TensorDict({"policy": x}, batch_size=[2]))
    assert torch.allclose(from_script, want, atol=1e-5)


def test_resume_continues_counts(trained, tmp_path):
    out = str(tmp_path / "r")
    assert main(["train", "local", "--out", out, *TINY]) == 0
    assert main(["train", "local", "--out", out, "--resume", *TINY]) == 0
    m = json.load(open(os.path.join(out, "metrics.json")))
    assert m["iterations"] == 4 and m["env_steps"] == 4 * 16 * 24 and len(m["history"]) == 4


def test_eval_json(trained, capsys):
    assert main(["eval", "--policy", trained, "--episodes", "10", "--seed", "5", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["episodes"] == 10 and 0 <= res["success_rate"] <= 1 and res["mean_final_distance_m"] > 0
    assert res["seed"] == 5 and "final_distance_m" not in res


def error_of(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "Traceback" not in err, err
    return err


def test_bad_inputs_give_one_line_errors(trained, tmp_path, capsys):
    assert "SnakeSpec.link_length is 0.12 here" in error_of(
        ["eval", "--policy", trained, "--set", "spec.link_length=0.12"], capsys)
    assert "SnakeSpec.k is 5 here" in error_of(["eval", "--policy", trained, "--set", "spec.k=5"], capsys)
    assert "is not a directory" in error_of(["eval", "--policy", str(tmp_path / "none")], capsys)
    broken = tmp_path / "broken"
    broken.mkdir()
    for f in ("spec.json", "config.json"):
        (broken / f).write_text(open(os.path.join(trained, f)).read())
    assert "policy.pt missing" in error_of(["eval", "--policy", str(broken)], capsys)
    (broken / "policy.pt").write_bytes(b"not a model")
    assert "is not a TorchScript policy" in error_of(["eval", "--policy", str(broken)], capsys)
    (broken / "config.json").write_text("{oops")
    assert "is not valid JSON" in error_of(["eval", "--policy", str(broken)], capsys)
    assert "no checkpoint at" in error_of(["train", "local", "--out", str(tmp_path / "x"), "--resume"], capsys)
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "model.pt").write_bytes(b"garbage")
    assert "has no config.json" in error_of(["train", "local", "--out", str(corrupt), "--resume", *TINY], capsys)
    (corrupt / "config.json").write_text(open(os.path.join(trained, "config.json")).read())
    assert "could not be loaded" in error_of(["train", "local", "--out", str(corrupt), "--resume", *TINY], capsys)
    assert "unknown key 'nope'" in error_of(["train", "local", "--set", "nope=1", "--out", str(tmp_path / "y")], capsys)
    assert "ReachConfig.episode_s" in error_of(
        ["train", "local", "--set", "reach.episode_s=-1", "--out", str(tmp_path / "z")], capsys)
    assert "preset.eval_episodes" in error_of(
        ["train", "local", "--set", "eval_episodes=0", "--out", str(tmp_path / "w")], capsys)
    assert "device: got 'cuda:9'" in error_of(["eval", "--policy", trained, "--device", "cuda:9"], capsys)


def test_cli_rejects_non_positive_counts(capsys):
    with pytest.raises(SystemExit) as e:
        main(["train", "local", "--iterations", "0"])
    assert e.value.code == 2 and "--iterations: got 0, allowed: an integer >= 1" in capsys.readouterr().err


def test_keep_best_exports_the_best_validated_policy(tmp_path, monkeypatch):
    """With validation success 0.5, 0.9, 0.3 the exported policy is iteration 2's, model.pt the last."""
    import modsnake_warp.train.driver as training

    real = training.run_episodes
    scores = iter([0.5, 0.9, 0.3])
    calls = []

    def fake(env, act):
        res = real(env, act)
        if len(calls) < 3:  # the three validation evaluations; the final test evaluation stays real
            res["success_rate"] = next(scores)
        calls.append(res["success_rate"])
        return res

    monkeypatch.setattr(training, "run_episodes", fake)
    out = str(tmp_path / "best")
    m = training.train_local(out, overrides={"num_envs": 8, "iterations": 3, "eval_every": 1, "eval_episodes": 8,
                                             "stack_validation": 0}, quiet=True)
    assert m["selected_iteration"] == 2 and [h["success_rate"] for h in m["history"]] == [0.5, 0.9, 0.3]
    best = torch.load(os.path.join(out, "model_best.pt"), weights_only=False)
    last = torch.load(os.path.join(out, "model.pt"), weights_only=False)
    assert best["infos"]["train_state"]["iteration"] == 2 and last["infos"]["train_state"]["iteration"] == 3
    script = torch.jit.load(os.path.join(out, "policy.pt"))
    x = torch.randn(4, 30)
    env = LocalReachEnv(SnakeSpec(), num_envs=2)
    for ck, same in ((best, True), (last, False)):
        trainer = PPOTrainer(env, load_preset("local")["runner"])
        trainer.alg.actor.load_state_dict(ck["actor_state_dict"])
        from tensordict import TensorDict

        out_ck = trainer.policy()(TensorDict({"policy": x}, batch_size=[4]))
        assert torch.allclose(script(x), out_ck, atol=1e-6) == same


def _trainer(**runner_keys):
    base = load_preset("local")["runner"]
    algorithm = {**base["algorithm"], "schedule": "fixed", "learning_rate": 1.0e-3, "num_learning_epochs": 1,
                 "num_mini_batches": 1}
    runner = {**base, "num_steps_per_env": 4, "algorithm": algorithm, **runner_keys}
    return PPOTrainer(LocalReachEnv(SnakeSpec(), num_envs=8, seed=0), runner)


def _moved(before, module):
    """The largest change of any parameter of ``module`` since ``before`` (a list of copies)."""
    return max(float((p.detach() - b).abs().max()) for p, b in zip(module.parameters(), before, strict=True))


def test_actor_lr_scale_scales_the_actors_first_adam_step():
    """Adam's first step moves every weight with a non-zero gradient by the learning rate (|m^/sqrt(v^)| = 1),
    so after one update of one mini-batch the actor's largest change is lr * scale and the critic's lr."""
    tr = _trainer(actor_lr_scale=0.1)
    actor, critic = tr.alg.actor, tr.alg.critic
    a0, c0 = [p.detach().clone() for p in actor.parameters()], [p.detach().clone() for p in critic.parameters()]
    tr.learn(1)
    assert _moved(a0, actor) == pytest.approx(1.0e-4, rel=1e-3)
    assert _moved(c0, critic) == pytest.approx(1.0e-3, rel=1e-3)


def test_critic_warmup_holds_the_actor_then_releases_it():
    tr = _trainer(critic_warmup=2)
    actor, critic = tr.alg.actor, tr.alg.critic
    a0, c0 = [p.detach().clone() for p in actor.parameters()], [p.detach().clone() for p in critic.parameters()]
    tr.learn(2)
    assert _moved(a0, actor) == 0.0 and _moved(c0, critic) > 0.0
    tr.learn(1)
    assert _moved(a0, actor) > 0.0


def test_actor_lr_keys_refuse_the_adaptive_schedule():
    from modsnake_warp.train.presets import check_runner
    from modsnake_warp.validate import ConfigError

    runner = {**load_preset("local")["runner"], "critic_warmup": 3}
    assert runner["algorithm"]["schedule"] == "adaptive"
    with pytest.raises(ConfigError, match=r"preset.runner.critic_warmup: got 3 with .*'adaptive', allowed: 0"):
        check_runner(runner, num_envs=64)


@pytest.mark.parametrize("mixed", [False, True])
def test_mixed_precision_autocasts_the_update_and_only_the_update(mixed):
    """runner.algorithm.use_mixed_precision (rsl-rl's): inside the PPO update the networks' linear layers compute in
    bfloat16 (seen by a hook on the actor's and the critic's first layer); collection, the weights and Adam's state
    stay float32. Off, nothing is bfloat16. A non-bool is refused in one line."""
    from modsnake_warp.train.presets import check_runner
    from modsnake_warp.validate import ConfigError

    base = load_preset("local")["runner"]
    tr = _trainer(algorithm={**base["algorithm"], "schedule": "fixed", "num_learning_epochs": 1,
                             "num_mini_batches": 1, "use_mixed_precision": mixed})
    seen = {"collect": set(), "update": set()}
    phase = {"now": "collect"}
    inner = tr.alg.update

    def update(*a, **k):
        phase["now"] = "update"
        try:
            return inner(*a, **k)
        finally:
            phase["now"] = "collect"

    tr.alg.update = update
    for model in (tr.alg.actor, tr.alg.critic):
        first = next(m for m in model.modules() if isinstance(m, torch.nn.Linear))
        first.register_forward_hook(lambda _m, _i, out: seen[phase["now"]].add(out.dtype))
    tr.learn(1)
    assert seen["collect"] == {torch.float32}
    assert seen["update"] == ({torch.bfloat16} if mixed else {torch.float32})
    assert all(p.dtype == torch.float32 for p in tr.alg.actor.parameters())
    assert all(s.dtype == torch.float32 for st in tr.alg.optimizer.state.values() for s in st.values()
               if torch.is_tensor(s) and s.is_floating_point())
    bad = {**base, "algorithm": {**base["algorithm"], "use_mixed_precision": "yes"}}
    with pytest.raises(ConfigError, match=r"preset.runner.algorithm.use_mixed_precision: got 'yes', allowed: True, "
                                          r"False or 'auto'"):
        check_runner(bad, num_envs=64)


def test_auto_mixed_precision_is_bfloat16_only_on_a_cpu_with_native_bfloat16(monkeypatch):
    """"auto" resolves to bfloat16 on a CPU whose flags name AVX512-BF16 or AMX-BF16 and to float32 on any other CPU
    and on a GPU; a resumed run keeps what it trained with; a bool is left alone."""
    from modsnake_warp.train import presets

    for flags, want in (({"avx2", "avx512f", "avx512_bf16"}, True), ({"avx2", "amx_bf16", "amx_tile"}, True),
                        ({"avx2", "avx512f", "avx512_vnni"}, False), (set(), False)):
        monkeypatch.setattr(presets, "_cpu_flags", lambda f=flags: f)
        assert presets.native_bfloat16("cpu") is want, flags
        assert presets.native_bfloat16("cuda:0") is False
        for saved, resolved in ((None, want), (False, False), (True, True)):
            algorithm = {"use_mixed_precision": "auto"}
            presets.resolve_mixed_precision(algorithm, "cpu", saved)
            assert algorithm["use_mixed_precision"] is resolved, (flags, saved)
        fixed = {"use_mixed_precision": False}
        presets.resolve_mixed_precision(fixed, "cpu")
        assert fixed["use_mixed_precision"] is False


def test_a_local_run_records_the_precision_auto_chose_on_this_cpu(tmp_path):
    """The local preset's "auto": config.json records a bool, bfloat16 exactly when /proc/cpuinfo lists a native
    bfloat16 instruction set (read here on its own); a run trained the other way resumes under "auto" as it
    trained (no --set needed, none refused)."""
    from modsnake_warp.train.driver import train_local

    flags = set()
    if os.path.isfile("/proc/cpuinfo"):
        flags = {w for line in open("/proc/cpuinfo") if line.startswith("flags") for w in line.split(":")[1].split()}
    want = "avx512_bf16" in flags or "amx_bf16" in flags
    tiny = {"num_envs": 8, "iterations": 1, "eval_every": 0, "eval_episodes": 8, "stack_validation": 0}

    def recorded(out):
        return json.load(open(os.path.join(out, "config.json")))["preset"]["runner"]["algorithm"]["use_mixed_precision"]

    out, other = str(tmp_path / "l"), str(tmp_path / "o")
    train_local(out, device="cpu", overrides=tiny)
    assert recorded(out) is want
    train_local(other, device="cpu", overrides={**tiny, "runner": {"algorithm": {"use_mixed_precision": not want}}})
    train_local(other, device="cpu", overrides=tiny, resume=True)
    assert recorded(other) is (not want)
    assert json.load(open(os.path.join(other, "metrics.json")))["iterations"] == 2


def test_keep_validated_writes_each_validated_iterate_as_a_policy_directory(tmp_path):
    """keep_validated: checkpoints/it_NNNNN/ per validation, loadable as a policy; the last one holds the weights
    of model.pt (the last iteration's checkpoint, read back into a fresh actor), the first ones other weights."""
    from tensordict import TensorDict

    from modsnake_warp.policy_io import load_policy_dir
    from modsnake_warp.train.driver import train_local

    out = str(tmp_path / "kv")
    train_local(out, overrides={"num_envs": 8, "iterations": 3, "eval_every": 1, "eval_episodes": 8,
                                "stack_validation": 0, "keep_validated": True}, quiet=True)
    dirs = sorted(os.listdir(os.path.join(out, "checkpoints")))
    assert dirs == ["it_00001", "it_00002", "it_00003"]
    last = torch.load(os.path.join(out, "model.pt"), weights_only=False)
    trainer = PPOTrainer(LocalReachEnv(SnakeSpec(), num_envs=2), load_preset("local")["runner"])
    trainer.alg.actor.load_state_dict(last["actor_state_dict"])
    x = torch.randn(4, 30)
    want = trainer.policy()(TensorDict({"policy": x}, batch_size=[4]))
    for name in dirs:
        pol = load_policy_dir(os.path.join(out, "checkpoints", name))
        meta = json.load(open(os.path.join(out, "checkpoints", name, "metrics.json")))
        assert pol.stage == "local" and meta["iteration"] == int(name[3:]) and meta["env_steps"] > 0
        assert torch.allclose(pol.policy(x), want, atol=1e-6) == (name == "it_00003")
