import os

import pytest
import torch
import warp as wp

wp.config.log_level = wp.LOG_WARNING  # Warp 1.19 prints every module load otherwise
torch.set_num_threads(1)


def devices():
    """Every device this machine has: cpu, plus cuda:N where present."""
    out = ["cpu"]
    if wp.is_cuda_available():
        out += [d.alias for d in wp.get_cuda_devices()]
    return out


@pytest.fixture(params=devices())
def device(request):
    return request.param


os.environ.setdefault("MODSNAKE_QUIET", "1")


@pytest.fixture(scope="session")
def tiny_local_dir(tmp_path_factory):
    """A local fold policy trained for 2 tiny iterations (enough to have real files and weights)."""
    from modsnake_warp.train.driver import train_local

    out = str(tmp_path_factory.mktemp("tiny_local"))
    train_local(out, overrides={"num_envs": 16, "iterations": 2, "eval_every": 0, "eval_episodes": 16}, quiet=True)
    return out
