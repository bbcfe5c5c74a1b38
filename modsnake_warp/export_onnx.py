"""ONNX export of a trained policy: ``DIR/policy.onnx`` beside ``DIR/policy.pt``.

The file maps ``obs`` [batch, obs_dim] float32 to ``actions`` [batch, num_actions] float32 with the observation
normaliser inside (as policy.pt), and the batch dimension is dynamic: rsl-rl's own ``export_policy_to_onnx``
fixes it at 1, which would make a runtime call once per world. Any ONNX runtime can run it without torch, e.g.
``onnxruntime.InferenceSession("policy.onnx").run(None, {"obs": obs})``.
"""

from __future__ import annotations

import contextlib
import copy
import io
import os
import warnings

import torch

#: ONNX opset of the exported files (rsl-rl exports with 18 too).
OPSET = 18
INPUT_NAME, OUTPUT_NAME = "obs", "actions"


def export_onnx(module: torch.nn.Module, obs_dim: int, path: str) -> str:
    """Write ``module`` (a deterministic policy, [B, obs_dim] -> [B, A], normaliser included) to ``path`` as ONNX
    with a dynamic batch dimension; returns ``path``. The module is copied to the CPU first; the original is left
    where it is. Written to a temporary file, then renamed, so a crash never leaves half a file."""
    model = copy.deepcopy(module).to("cpu").eval()
    dummy = torch.zeros(2, obs_dim)  # 2, not 1: a batch of 1 lets the tracer fold the batch size into constants
    tmp = f"{path}.tmp"
    # The TorchScript-based exporter: it handles rsl-rl's modules as they are, and needs no onnxscript.
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")  # its deprecation notice and tracer warnings, on every export
        torch.onnx.export(
            model, (dummy,), tmp, input_names=[INPUT_NAME], output_names=[OUTPUT_NAME], opset_version=OPSET,
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}}, dynamo=False,
        )
    os.replace(tmp, path)
    return path


def export_rsl_policy_onnx(runner, out: str, filename: str = "policy.onnx") -> str:
    """Export an rsl-rl ``OnPolicyRunner``'s current deterministic actor to ``out/filename`` (see
    :func:`export_onnx`); the same actor ``runner.export_policy_to_jit`` writes to policy.pt."""
    module = runner.alg.get_policy().as_onnx(verbose=False)
    return export_onnx(module, module.input_size, os.path.join(out, filename))
