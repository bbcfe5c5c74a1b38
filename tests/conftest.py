import os

import pytest
import torch
import warp as wp

wp.config.quiet = True
wp.config.log_level = wp.LOG_WARNING  # Warp 1.19: quiet alone still prints module loads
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
