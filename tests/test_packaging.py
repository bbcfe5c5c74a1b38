"""kernels/ and train/ import only as modsnake_warp.kernels / modsnake_warp.train, from a built wheel too."""

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_installed_package_maps_folders_into_namespace(tmp_path):
    # From an empty folder, so the repository root is not on sys.path (``python -m pytest`` puts it there).
    code = (
        "import modsnake_warp.kernels as K, modsnake_warp.train as T;"
        "assert hasattr(K, 'launch_eval_fold_frames');"
        "import importlib.util as u;"
        "assert u.find_spec('kernels') is None and u.find_spec('train') is None, 'bare top-level package';"
        "print('ok')"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert run.returncode == 0 and run.stdout.strip().endswith("ok"), run.stderr[-2000:]


def test_built_wheel_imports_under_namespace(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)],
        capture_output=True, text=True,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = tmp_path.glob("modsnake_warp-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for sub in ("kernels/fold_frames.py", "kernels/chain.py", "train/__init__.py", "envs/reuse.py", "usd/rollout.py",
                "physics/chain.py"):
        assert f"modsnake_warp/{sub}" in names, sub
    assert not any(n.startswith(("kernels/", "train/")) for n in names), "bare top-level package in the wheel"
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    # Run from an empty folder with only the unpacked wheel ahead of the environment's packages.
    code = (
        "import modsnake_warp, modsnake_warp.kernels as K, modsnake_warp.train as T, sys;"
        f"assert K.__file__.startswith({str(site)!r}), K.__file__;"
        f"assert T.__file__.startswith({str(site)!r}), T.__file__;"
        "from modsnake_warp.kernels import launch_eval_fold_frames;"
        "print('ok')"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
    )
    assert run.returncode == 0 and run.stdout.strip().endswith("ok"), run.stderr[-2000:]
