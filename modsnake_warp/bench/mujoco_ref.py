"""The CPU reference: the same chain in plain MuJoCo (the C library), stepped by ``mujoco.rollout``.

The MJCF is written from the spec: capsule geoms with ``fromto`` and ``density`` (MuJoCo derives the same masses
and inertias), the same hinge axes and ranges, every joint's own armature and ``<position>`` actuator gains
(kp, kv) from ``SnakeSpec.joint_gains`` (what the Newton model gets: the servo profile scales ke / kd per joint,
inertia_armature the armature too), gravity on, contacts off, integrator ``implicitfast`` (what Newton's
SolverMuJoCo uses), body ``gravcomp`` in place of our feed-forward torques, and timestep = control_dt / 4, so
one control step is 4 physics steps as on Newton's MuJoCo path (tests/test_bench.py checks it joint by joint
against the Newton model).
"""

# pyright: reportAttributeAccessIssue=false
# (mujoco ships compiled modules without type stubs: every attribute of theirs reads as unknown)

from __future__ import annotations

import os

import numpy as np

from .timing import rate

PHYS_PER_CONTROL = 4  # physics steps per control step (Newton's SolverMuJoCo default substeps)
CHUNK = 10  # control steps per mujoco.rollout call


def random_targets(spec, worlds: int, seed: int = 0) -> np.ndarray:
    """[worlds, dof] joint targets drawn uniformly inside the spec's target range (seeded)."""
    rng = np.random.default_rng(seed)
    return spec.target_low + (spec.target_high - spec.target_low) * rng.random((worlds, spec.dof))


def snake_mjcf(spec) -> str:
    """MJCF of the spec's chain for plain MuJoCo (see the module docstring for what is matched)."""
    L, r = spec.link_length, spec.link_radius
    px, py, pz, qx, qy, qz, qw = spec.base_pose
    dt = spec.control_dt / PHYS_PER_CONTROL
    gravity = "0 0 -9.81" if spec.gravity else "0 0 0"
    gravcomp = 1 if spec.gravity and spec.gravity_compensation else 0
    axis = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}
    bodies, actuators = [], []
    gains = spec.joint_gains()
    for j in range(spec.dof):
        ke, kd, armature = gains[j]
        name = f"fold{j // spec.k}_joint{j % spec.k}"
        frame = f'pos="{px} {py} {pz}" quat="{qw} {qx} {qy} {qz}"' if j == 0 else f'pos="{L} 0 0"'
        bodies.append(
            f'<body name="link{j}" {frame} gravcomp="{gravcomp}">'
            f'<joint name="{name}" type="hinge" axis="{axis[spec.axis_of(j % spec.k)]}" limited="true" '
            f'range="{spec.limit_lower} {spec.limit_upper}" armature="{armature!r}"/>'
            f'<geom type="capsule" fromto="0 0 0 {L} 0 0" size="{r}" density="{spec.link_density}" '
            'contype="0" conaffinity="0"/>'
        )
        actuators.append(
            f'<position joint="{name}" kp="{ke!r}" kv="{kd!r}" ctrllimited="true" '
            f'ctrlrange="{spec.target_low} {spec.target_high}"/>'
        )
    return (
        '<mujoco model="snake"><compiler angle="radian" autolimits="true"/>'
        f'<option timestep="{dt}" gravity="{gravity}" integrator="implicitfast"><flag contact="disable"/></option>'
        f"<worldbody>{''.join(bodies)}{'</body>' * spec.dof}</worldbody>"
        f"<actuator>{''.join(actuators)}</actuator></mujoco>"
    )


def rollout_rate(spec, worlds: int, seconds: float, threads: int | None = None) -> float:
    """Env control steps/s of ``mujoco.rollout`` on ``threads`` threads (default: all cores) for ``worlds``
    worlds with fixed random controls (chained calls of CHUNK control steps; rollout's state recording included)."""
    import mujoco
    import mujoco.rollout

    threads = threads or os.cpu_count() or 1
    m = mujoco.MjModel.from_xml_string(snake_mjcf(spec))
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d0 = mujoco.MjData(m)
    mujoco.mj_forward(m, d0)
    state0 = np.empty(mujoco.mj_stateSize(m, full))
    mujoco.mj_getState(m, d0, state0, full)
    nstep = PHYS_PER_CONTROL * CHUNK
    control = np.ascontiguousarray(np.repeat(random_targets(spec, worlds)[:, None, :], nstep, axis=1))
    init = np.tile(state0, (worlds, 1))
    out = np.empty((worlds, nstep, state0.size))
    with mujoco.rollout.Rollout(nthread=threads) as pool:
        datas = [mujoco.MjData(m) for _ in range(threads)]

        def run(count):
            for _ in range(count):
                pool.rollout(m, datas, init, control, nstep=nstep, state=out)
                init[:] = out[:, -1]

        return worlds * CHUNK * rate(run, seconds)
