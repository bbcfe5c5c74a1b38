"""The simulated snake: PD tracking, stability, per-world resets, determinism, both solvers."""

import numpy as np
import pytest
import torch
from reference import chain_frames, transform7_to_matrix

from modsnake_warp import SnakeSpec
from modsnake_warp.sim import Sim

SOLVERS = ["featherstone", "mujoco", "chain"]


def spec_for(solver: str, **changes) -> SnakeSpec:
    """The default snake, or for Featherstone (explicit drives, NaN on the servo snake) the inertia_armature one."""
    if solver == "featherstone":
        return SnakeSpec.variant("inertia_armature", solver=solver, **changes)
    return SnakeSpec(solver=solver, **changes)


def random_targets(gen, shape, low, high):
    return torch.rand(shape, generator=gen) * (high - low) + low


@pytest.mark.parametrize("solver", SOLVERS)
def test_tracks_random_targets_under_gravity(device, solver):
    spec = spec_for(solver)
    sim = Sim(spec, num_worlds=8, device=device)
    gen = torch.Generator().manual_seed(0)
    target = random_targets(gen, (8, spec.dof), spec.target_low, spec.target_high).to(sim.command.device)
    for _ in range(int(2.0 * spec.control_hz)):  # 2 s
        sim.step(target)
    err = (sim.joint_q - target).abs().max().item()
    assert err < 0.01, f"{solver}: final joint error {err:.4f} rad after 2 s"
    # The simulator's link frames agree with the chain loop at the reached angles.
    q = sim.joint_q[3].cpu().numpy()
    _, tips, _ = chain_frames(spec, q)
    assert np.allclose(sim.fold_tip[3, -1, :3].cpu().numpy(), tips[-1][:3, 3], atol=1e-4)


@pytest.mark.parametrize("solver", SOLVERS)
def test_no_nan_under_wild_targets(solver):
    spec = spec_for(solver)
    sim = Sim(spec, num_worlds=16)
    gen = torch.Generator().manual_seed(1)
    for step in range(int(10.0 * spec.control_hz)):  # 10 s, new targets every 0.5 s, up to twice the limits
        if step % 25 == 0:
            target = random_targets(gen, (16, spec.dof), -3.0, 3.0)
        sim.step(target)
        if step % 50 == 49:
            assert torch.isfinite(sim.joint_q).all() and torch.isfinite(sim.joint_qd).all(), f"NaN at step {step}"
    q = sim.joint_q
    assert (q > spec.limit_lower - 0.1).all() and (q < spec.limit_upper + 0.1).all()
    assert torch.isfinite(sim.body_q).all() and torch.isfinite(sim.fold_tip).all()


@pytest.mark.parametrize("solver", SOLVERS)
def test_reset_subset_leaves_other_worlds_bit_identical(solver):
    spec = spec_for(solver)
    gen = torch.Generator().manual_seed(2)
    target = random_targets(gen, (6, spec.dof), spec.target_low, spec.target_high)
    a, b = Sim(spec, num_worlds=6), Sim(spec, num_worlds=6)
    for _ in range(10):
        a.step(target)
        b.step(target)
    new_q = random_targets(gen, (2, spec.dof), -1.0, 1.0)
    a.reset([1, 4], q=new_q)
    keep = [0, 2, 3, 5]
    assert torch.equal(a.joint_q[1], new_q[0]) and torch.equal(a.joint_qd[4], torch.zeros(spec.dof))
    # The reset worlds' link frames follow their new angles.
    _, tips, _ = chain_frames(spec, new_q[1].numpy())
    assert np.allclose(a.fold_tip[4, -1, :3].numpy(), tips[-1][:3, 3], atol=1e-5)
    for _ in range(10):
        a.step(target)
        b.step(target)
    for name in ("joint_q", "joint_qd", "body_q", "fold_tip"):
        assert torch.equal(getattr(a, name)[keep], getattr(b, name)[keep]), name
    assert not torch.equal(a.joint_q[[1, 4]], b.joint_q[[1, 4]])


def test_reset_accepts_mask_and_rejects_bad_indices():
    sim = Sim(SnakeSpec(), num_worlds=3)
    sim.reset(torch.tensor([True, False, True]), q=torch.full((2, 12), 0.3))
    assert torch.allclose(sim.joint_q[[0, 2]], torch.tensor(0.3)) and torch.equal(sim.joint_q[1], torch.zeros(12))
    with pytest.raises(ValueError, match="allowed: 0..2"):
        sim.reset([3])
    with pytest.raises(ValueError, match=r"allowed: \(3,\)"):
        sim.reset(torch.tensor([True, False]))


def rollout(spec, worlds, seed, steps=60):
    sim = Sim(spec, num_worlds=worlds)
    gen = torch.Generator().manual_seed(seed)
    out = []
    for step in range(steps):
        if step % 20 == 0:
            target = random_targets(gen, (worlds, spec.dof), -1.6, 1.6)
        sim.step(target)
        out.append(sim.joint_q[0].clone())
    return torch.stack(out)


@pytest.mark.parametrize("solver", SOLVERS)
def test_same_seed_bit_identical_and_world0_independent_of_batch(solver):
    spec = spec_for(solver)
    r1 = rollout(spec, 4, seed=5)
    assert torch.equal(r1, rollout(spec, 4, seed=5))
    # World 0 gets the same targets when the batch grows only if they are drawn for it first: draw per world.
    gen = torch.Generator().manual_seed(9)
    t0 = random_targets(gen, (1, spec.dof), -1.4, 1.4)
    trajs = []
    for worlds in (1, 16):
        sim = Sim(spec, num_worlds=worlds)
        others = random_targets(torch.Generator().manual_seed(worlds), (worlds - 1, spec.dof), -1.4, 1.4)
        target = torch.cat([t0, others])
        for _ in range(40):
            sim.step(target)
        trajs.append(sim.joint_q[0].clone())
    assert torch.equal(trajs[0], trajs[1])


def test_device_error_is_one_line():
    with pytest.raises(ValueError, match=r"device: got 'cuda:7', allowed: \['cpu'"):
        Sim(SnakeSpec(), num_worlds=1, device="cuda:7")


def test_bad_world_count():
    with pytest.raises(ValueError, match="num_worlds: got 0, allowed: an integer >= 1"):
        Sim(SnakeSpec(), num_worlds=0)


def test_uncaptured_odd_substeps_matches_views():
    spec = SnakeSpec(substeps=11, graph_capture=False)
    sim = Sim(spec, num_worlds=2)
    for _ in range(30):
        sim.step(torch.full((2, spec.dof), 0.5))
    # The views still point at the newest state: joint angles move toward the target.
    assert (sim.joint_q - 0.5).abs().max() < 0.3
    M = transform7_to_matrix(sim.fold_tip[0, -1].numpy())
    _, tips, _ = chain_frames(spec, sim.joint_q[0].numpy())
    assert np.allclose(M[:3, 3], tips[-1][:3, 3], atol=1e-5)


def test_too_coarse_featherstone_step_is_refused_before_it_goes_nan():
    from modsnake_warp import SpecError

    # 5 substeps (4 ms) went NaN within 30 control steps when measured; the check names the field and the fix.
    with pytest.raises(SpecError, match=r"SnakeSpec.substeps: 5 .*allowed: substeps >= \d+"):
        Sim(spec_for("featherstone", substeps=5, graph_capture=False), num_worlds=1)
    Sim(SnakeSpec(substeps=5, graph_capture=False, solver="mujoco"), num_worlds=1)  # implicit drives: fine
    Sim(SnakeSpec(substeps=5, graph_capture=False, solver="chain"), num_worlds=1)


def test_post_step_callbacks_see_every_control_step_until_removed(device):
    """A recorder registered with add_post_step gets the sim after each step, with that step's link frames."""
    spec = SnakeSpec(n=1, k=3)
    sim = Sim(spec, num_worlds=2, device=device)
    seen = []
    remove = sim.add_post_step(lambda s: seen.append((s is sim, s.body_q.clone())))
    sim.command.fill_(0.5)
    frames = []
    for _ in range(3):
        sim.step()
        frames.append(sim.body_q.clone())
    remove()
    sim.step()
    assert len(seen) == 3 and all(same for same, _ in seen)
    for (_, got), want in zip(seen, frames):
        assert torch.equal(got, want)
    assert not torch.equal(frames[0], frames[2])  # the snake moved: the frames are the steps' own
