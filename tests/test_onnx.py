"""ONNX export: DIR/policy.onnx beside policy.pt gives the TorchScript policy's actions at any batch size."""

import os

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from modsnake_warp.export_onnx import INPUT_NAME, export_onnx


def onnx_session(path):
    return ort.InferenceSession(path, providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("batch", [1, 4096])
def test_policy_onnx_matches_torchscript(tiny_local_dir, batch):
    path = os.path.join(tiny_local_dir, "policy.onnx")
    assert os.path.isfile(path), "train must write policy.onnx beside policy.pt"
    jit = torch.jit.load(os.path.join(tiny_local_dir, "policy.pt"))
    sess = onnx_session(path)
    (inp,) = sess.get_inputs()
    assert inp.name == INPUT_NAME and not isinstance(inp.shape[0], int), f"batch dim must be dynamic: {inp.shape}"
    gen = torch.Generator().manual_seed(batch)
    obs_dim = int(inp.shape[1])
    obs = torch.randn(batch, obs_dim, generator=gen) * 2.0  # off the normaliser's mean: it must be inside both
    want = jit(obs).detach().numpy()
    got = np.asarray(sess.run(None, {INPUT_NAME: obs.numpy()})[0])
    assert got.shape == want.shape == (batch, 6)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_export_onnx_keeps_the_normaliser_and_checks(tmp_path):
    from modsnake_warp.train.a3c import ActorCritic

    torch.manual_seed(0)
    ac = ActorCritic(20, 4, (32, 32))
    ac.obs_norm.update(torch.randn(500, 20) * 3.0 + 5.0)  # a normaliser far from identity
    path = export_onnx(ac.actor, 20, str(tmp_path / "policy.onnx"))
    onnx.checker.check_model(onnx.load(path))
    obs = torch.randn(4096, 20) * 3.0 + 5.0
    got = np.asarray(onnx_session(path).run(None, {INPUT_NAME: obs.numpy()})[0])
    with torch.no_grad():
        np.testing.assert_allclose(got, ac.actor(obs).numpy(), rtol=1e-5, atol=1e-5)
        # Without the normaliser the actions differ: the file must hold it.
        assert not np.allclose(got, ac.actor[1](obs).numpy(), atol=1e-3)
    assert not os.path.exists(path + ".tmp")
