"""The fold-shared global policy (train/fold_shared.py, issue #29's lever 4): its per-fold rows against the
global observation's layout read the slow way, one network applied to every fold (checked against a NumPy MLP
of its weights), the same policy file on other n, and the stages that may name it."""

import json
import os

import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose

from modsnake_warp import SnakeSpec
from modsnake_warp.cli import main
from modsnake_warp.envs import ReuseConfig, ReuseEnv
from modsnake_warp.kernels.observations import global_obs_dim
from modsnake_warp.policy_io import load_policy_dir
from modsnake_warp.train.fold_shared import FoldSharedMLPModel, fold_feature_dim, fold_features

TINY = ["--num-envs", "8", "--iterations", "2", "--set", "eval_every=0", "--set", "eval_episodes=8"]
SHARED = ["--set", "runner.actor.class_name=FoldSharedMLPModel", "--set", "runner.critic.class_name=FoldSharedMLPModel",
          "--set", "reuse.theta_folds=0", "--set", "reuse.theta_last_from=0"]


def rows_reference(x: np.ndarray, n: int, k: int, P: int) -> np.ndarray:
    """Fold i's row read off kernels/observations.compute_global_observations' layout, one column at a time."""
    c = 12 + 6 * n
    out = []
    for b in range(x.shape[0]):
        per = []
        for i in range(n):
            row = list(x[b, :12]) + list(x[b, 12 + 6 * i: 18 + 6 * i])
            row += [x[b, c + i * k + j] for j in range(k)]  # q of fold i
            row += [x[b, c + n * k + i * k + j] for j in range(k)]  # scaled qd of fold i
            row += [x[b, c + 2 * n * k + i * P + p] for p in range(P)]  # theta of fold i
            row += list(x[b, 12 + 6 * (i - 1): 15 + 6 * (i - 1)]) if i > 0 else [0.0, 0.0, 0.0]  # its base
            row += [i, n - 1 - i]
            per.append(row)
        out.append(per)
    return np.asarray(out)


@pytest.mark.parametrize("n", [1, 2, 4])
def test_fold_rows_follow_the_global_layout(n):
    k, P = 6, 3
    x = torch.randn(3, global_obs_dim(n, k, P), generator=torch.Generator().manual_seed(n))
    rows = fold_features(x, k, P)
    assert rows.shape == (3, n, fold_feature_dim(k, P))
    assert_allclose(rows.numpy(), rows_reference(x.numpy(), n, k, P), atol=0)


def test_fold_rows_of_a_real_global_observation(tiny_local_dir):
    """On ReuseEnv's own observation: fold i's q columns are its joints' angles, its theta columns its theta."""
    env = ReuseEnv(SnakeSpec(n=3), load_policy_dir(tiny_local_dir), num_envs=2, seed=4)
    P = ReuseConfig().theta_per_fold(6)
    theta = 0.3 * torch.randn(2, env.num_actions, generator=torch.Generator().manual_seed(5))
    env.step(theta)
    rows = fold_features(env.get_observations()["policy"], 6, P)
    q = env.sim.joint_q.reshape(2, 3, 6)
    assert_allclose(rows[:, :, 18:24].numpy(), q.numpy(), atol=1e-6)
    assert_allclose(rows[:, 1:, 30 + P: 33 + P].numpy(), rows[:, :-1, 12:15].numpy(), atol=0)  # base = tip before


def mlp_numpy(model, rows: np.ndarray) -> np.ndarray:
    """The model's MLP (Linear / ELU layers) applied to rows [..., F] with NumPy, normalizer first."""
    h = (rows - model.obs_normalizer._mean.numpy()) / (model.obs_normalizer._std.numpy() + model.obs_normalizer.eps)
    for layer in model.mlp:
        if isinstance(layer, torch.nn.Linear):
            h = h @ layer.weight.detach().numpy().T + layer.bias.detach().numpy()
        else:
            h = np.where(h > 0, h, np.expm1(h))  # ELU
    return h


def test_one_network_for_every_fold_on_any_n():
    from tensordict import TensorDict

    k, P, n = 6, 3, 2
    obs = TensorDict({"policy": torch.randn(5, global_obs_dim(n, k, P))}, batch_size=[5])
    groups = {"actor": ["policy"], "critic": ["policy"]}
    torch.manual_seed(0)
    actor = FoldSharedMLPModel(obs, groups, "actor", n * P, [16, 8], obs_normalization=True, fold_k=k,
                               theta_per_fold=P, distribution_cfg={"class_name": "GaussianDistribution",
                                                                   "init_std": 0.1, "std_type": "scalar"})
    critic = FoldSharedMLPModel(obs, groups, "critic", 1, [16, 8], obs_normalization=True, fold_k=k,
                                theta_per_fold=P)
    for m in (actor, critic):
        m.update_normalization(obs)  # statistics over every fold's row: not the identity any more
    assert not torch.allclose(actor.obs_normalizer._std, torch.ones_like(actor.obs_normalizer._std))
    x = obs["policy"]
    rows = rows_reference(x.numpy(), n, k, P)
    assert_allclose(actor(obs).detach().numpy(), mlp_numpy(actor, rows).reshape(5, n * P), rtol=1e-5, atol=1e-5)
    assert_allclose(critic(obs).detach().numpy(), mlp_numpy(critic, rows).mean(axis=1), rtol=1e-5, atol=1e-5)
    # The exported policy takes any n: on 5 folds each fold gets the same network's answer to its own row.
    jit = torch.jit.script(actor.as_jit())
    x5 = torch.randn(4, global_obs_dim(5, k, P))
    assert_allclose(jit(x5).detach().numpy(), mlp_numpy(actor, rows_reference(x5.numpy(), 5, k, P)).reshape(4, 5 * P),
                    rtol=1e-5, atol=1e-5)


def test_trained_on_two_folds_runs_on_three(tiny_local_dir, tmp_path, capsys):
    out = str(tmp_path / "shared")
    assert main(["train", "global", "--local", tiny_local_dir, "--out", out, *TINY, *SHARED]) == 0
    saved = json.load(open(os.path.join(out, "config.json")))["preset"]["runner"]
    assert saved["actor"]["class_name"] == saved["critic"]["class_name"] == "FoldSharedMLPModel"
    capsys.readouterr()
    assert main(["eval", "--policy", out, "--episodes", "6", "--set", "spec.n=3", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["episodes"] == 6 and res["stage"] == "global"


def test_only_layer_2_may_name_it(tmp_path, capsys):
    assert main(["train", "local", "--out", str(tmp_path / "l"), *TINY, *SHARED[:2]]) == 2
    err = capsys.readouterr().err
    assert "preset.runner.actor.class_name: FoldSharedMLPModel is a layer-2 (train global) model" in err
    assert not os.path.exists(tmp_path / "l")
    assert main(["train", "global", "--out", str(tmp_path / "g"), "--set", "runner.actor.class_name=Transformer"]) == 2
    assert "preset.runner.actor.class_name" in capsys.readouterr().err
    # theta on the last fold only; the fold-shared actor gives theta to every fold
    assert main(["train", "global", "--out", str(tmp_path / "g"), "--local", str(tmp_path), *SHARED[:4],
                 "--set", "reuse.theta_folds=1"]) == 2
    assert ("--set reuse.theta_folds: got 1 with runner.actor.class_name FoldSharedMLPModel, allowed: 0"
            in capsys.readouterr().err)
    # nor from n folds on (the layer-2 preset's 4): a fold-shared policy file runs on any n
    assert main(["train", "global", "--out", str(tmp_path / "g"), "--local", str(tmp_path), *SHARED[:4]]) == 2
    assert ("--set reuse.theta_last_from: got 4 with runner.actor.class_name FoldSharedMLPModel, allowed: 0"
            in capsys.readouterr().err)


def test_fine_tuned_on_three_folds_from_two(tiny_local_dir, tmp_path, capsys):
    src, dst = str(tmp_path / "two"), str(tmp_path / "three")
    assert main(["train", "global", "--local", tiny_local_dir, "--out", src, *TINY, *SHARED]) == 0
    slow = ["--set", "runner.algorithm.learning_rate=1e-12", "--iterations", "1"]  # the start, barely trained
    assert main(["train", "global", "--local", tiny_local_dir, "--out", dst, *TINY, *SHARED, *slow,
                 "--set", "spec.n=3", "--set", f"init_from={src}"]) == 0
    a, b = (torch.jit.load(os.path.join(d, "policy.pt")) for d in (src, dst))
    wa, wb = ({k: v for k, v in m.state_dict().items() if k.startswith("mlp.")} for m in (a, b))
    assert wa.keys() == wb.keys() and len(wa) >= 4
    for key in wa:
        assert_allclose(wb[key].numpy(), wa[key].numpy(), atol=1e-6, err_msg=key)
    # The start is the source's best validated checkpoint (model_best.pt; here its iteration 0, validated first).
    ck_a = torch.load(os.path.join(src, "model_best.pt"), weights_only=False)["actor_state_dict"]
    ck_b = torch.load(os.path.join(dst, "model.pt"), weights_only=False)["actor_state_dict"]
    std_a, std_b = ck_a["distribution.std_param"], ck_b["distribution.std_param"]
    assert std_a.shape == (2 * 3,) and std_b.shape == (3 * 3,)
    assert_allclose(std_b.numpy(), std_a.reshape(2, 3).mean(0).repeat(3).numpy(), atol=1e-6)
    capsys.readouterr()
    # An MLP run cannot start from it, nor can anything start from a fold policy.
    assert main(["train", "global", "--local", tiny_local_dir, "--out", str(tmp_path / "x"), *TINY,
                 "--set", f"init_from={src}"]) == 2
    assert "preset.init_from: needs runner.actor.class_name" in capsys.readouterr().err
    assert main(["train", "global", "--local", tiny_local_dir, "--out", str(tmp_path / "y"), *TINY, *SHARED,
                 "--set", f"init_from={tiny_local_dir}"]) == 2
    assert "holds a 'local' policy of another network" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "x") and not os.path.exists(tmp_path / "y")
