"""SolverChain against the Lagrangian NumPy reference (chain_reference.py), Newton's eval_fk and physics."""

from __future__ import annotations

import math

import newton
import numpy as np
import pytest
import torch
import warp as wp
from chain_reference import ChainReference, drive_terms
from numpy.testing import assert_allclose

from modsnake_warp import SnakeSpec
from modsnake_warp.builder import build_model
from modsnake_warp.physics import SolverChain
from modsnake_warp.physics.chain import ChainModelError
from modsnake_warp.sim import Sim


def random_chain_model(rng, links: int, worlds: int, device) -> newton.Model:
    """Serial chains with random axes, joint anchors (rotated), child offsets, masses and inertias."""

    def rand_quat():
        q = rng.normal(size=4)
        return wp.quat(*(q / np.linalg.norm(q)))

    b = newton.ModelBuilder(gravity=(0.0, 0.0, -9.81))
    parent, joints = -1, []
    for j in range(links):
        link = b.add_link()
        b.add_shape_box(link, hx=0.05 + 0.05 * rng.random(), hy=0.02, hz=0.03,
                        cfg=newton.ModelBuilder.ShapeConfig(density=500 + 1000 * rng.random(), has_shape_collision=False))
        axis = rng.normal(size=3)
        joints.append(b.add_joint_revolute(
            parent=parent, child=link,
            parent_xform=wp.transform(wp.vec3(*(0.1 * rng.normal(size=3))), rand_quat()),
            child_xform=wp.transform(wp.vec3(*(0.03 * rng.normal(size=3))), rand_quat()),
            axis=wp.vec3(*(axis / np.linalg.norm(axis))),
            target_ke=50 + 100 * rng.random(), target_kd=1 + 3 * rng.random(), armature=0.01 * rng.random(),
            limit_lower=-1.0, limit_upper=1.0, limit_ke=800.0, limit_kd=5.0,
        ))  # fmt: skip
        parent = link
    b.add_articulation(joints)
    scene = newton.ModelBuilder(gravity=(0.0, 0.0, -9.81))
    scene.replicate(b, copy_count=worlds)
    return scene.finalize(device=device)


def random_inputs(rng, model, spread: float = 1.3):
    """Random q (some past the limits), qd, targets and joint forces, as NumPy float32 arrays."""
    J = model.joint_count
    return {
        "q": rng.uniform(-spread, spread, J).astype(np.float32),
        "qd": rng.uniform(-3.0, 3.0, J).astype(np.float32),
        "target_q": rng.uniform(-1.0, 1.0, J).astype(np.float32),
        "target_qd": rng.uniform(-0.5, 0.5, J).astype(np.float32),
        "joint_f": rng.uniform(-0.5, 0.5, J).astype(np.float32),
    }


THETA = {"midpoint": 0.5, "euler": 1.0, "theta": 0.6}  # each integrator's weight of the step's end


def kernel_qdd(model, inputs, dt, integrator="midpoint"):
    solver = SolverChain(model, substeps=1, integrator=integrator, theta=THETA["theta"])
    state, control = model.state(), model.control()
    state.joint_q.assign(inputs["q"])
    state.joint_qd.assign(inputs["qd"])
    control.joint_target_q.assign(inputs["target_q"])
    control.joint_target_qd.assign(inputs["target_qd"])
    control.joint_f.assign(inputs["joint_f"])
    return solver.eval_qdd(state, control, dt).numpy().astype(np.float64)


def reference_qdd(model, inputs, dt, integrator="midpoint"):
    """Per chain: the Lagrangian reference with the implicit drive terms of ``drive_terms``."""
    g = model.gravity.numpy()[0].astype(np.float64)
    starts = model.articulation_start.numpy()
    out = np.zeros(model.joint_count)
    f64 = {k: v.astype(np.float64) for k, v in inputs.items()}
    params = {k: getattr(model, f"joint_{k}").numpy().astype(np.float64)
              for k in ("target_ke", "target_kd", "limit_lower", "limit_upper", "limit_ke", "limit_kd")}  # fmt: skip
    for a in range(len(starts) - 1):
        js = slice(int(starts[a]), int(starts[a + 1]))
        ref = ChainReference(model, js.start, js.stop - js.start)
        tau, diag = drive_terms(
            f64["q"][js], f64["qd"][js], dt, f64["target_q"][js], f64["target_qd"][js], f64["joint_f"][js],
            params["target_ke"][js], params["target_kd"][js], params["limit_lower"][js], params["limit_upper"][js],
            params["limit_ke"][js], params["limit_kd"][js], theta=THETA[integrator],
        )
        out[js] = ref.qdd(f64["q"][js], f64["qd"][js], tau, g, diag)
    return out


@pytest.mark.parametrize("dt,integrator", [(0.0, "midpoint"), (0.005, "midpoint"), (0.005, "euler"), (0.005, "theta")])
def test_accelerations_match_lagrangian_reference_on_random_chains(device, dt, integrator):
    rng = np.random.default_rng(1)
    model = random_chain_model(rng, links=7, worlds=3, device=device)
    inputs = random_inputs(rng, model)
    got, want = kernel_qdd(model, inputs, dt, integrator), reference_qdd(model, inputs, dt, integrator)
    assert np.isfinite(want).all() and np.abs(want).max() > 1.0  # a state that exercises the dynamics
    assert_allclose(got, want, rtol=1e-4, atol=1e-4 * np.abs(want).max())


@pytest.mark.parametrize("gain_profile", ["inertia_armature", "servo", "uniform"])
def test_accelerations_match_reference_on_the_snake(device, gain_profile):
    rng = np.random.default_rng(2)
    spec = SnakeSpec(n=2, k=6, gain_profile=gain_profile, armature=0.001)
    model = build_model(spec, 4, device)
    inputs = random_inputs(rng, model, spread=1.6)
    for dt in (0.0, 0.005):
        got, want = kernel_qdd(model, inputs, dt), reference_qdd(model, inputs, dt)
        assert_allclose(got, want, rtol=1e-4, atol=1e-4 * np.abs(want).max())


@pytest.mark.parametrize("integrator", ["midpoint", "euler", "theta"])
def test_step_is_the_theta_method_and_writes_newton_body_frames(device, integrator):
    rng = np.random.default_rng(3)
    model = random_chain_model(rng, links=5, worlds=2, device=device)
    inputs = random_inputs(rng, model)
    dt = 0.004
    qdd = reference_qdd(model, inputs, dt, integrator)
    solver = SolverChain(model, substeps=1, integrator=integrator, theta=THETA["theta"])
    s_in, s_out, control = model.state(), model.state(), model.control()
    s_in.joint_q.assign(inputs["q"])
    s_in.joint_qd.assign(inputs["qd"])
    control.joint_target_q.assign(inputs["target_q"])
    control.joint_target_qd.assign(inputs["target_qd"])
    control.joint_f.assign(inputs["joint_f"])
    solver.step(s_in, s_out, control, None, dt)
    qd_new = inputs["qd"] + dt * qdd
    assert_allclose(s_out.joint_qd.numpy(), qd_new, rtol=1e-4, atol=1e-5)
    t = THETA[integrator]  # q' = q + dt ((1 - t) qd + t qd'): t = 1/2 the trapezoid, 1 symplectic Euler
    assert_allclose(s_out.joint_q.numpy(), inputs["q"] + dt * ((1 - t) * inputs["qd"] + t * qd_new), rtol=1e-5, atol=1e-6)
    fk = model.state()
    newton.eval_fk(model, s_out.joint_q, s_out.joint_qd, fk)
    assert_allclose(s_out.body_q.numpy(), fk.body_q.numpy(), atol=2e-6)
    assert_allclose(s_out.body_qd.numpy(), fk.body_qd.numpy(), atol=2e-5)


def test_passive_pendulum_conserves_energy():
    """Drives off, no damping, no limits hit: a free swinging 6-link chain keeps its energy (semi-implicit Euler
    drifts little and does not grow at a fine step)."""
    spec = SnakeSpec(n=1, k=6, gain_profile="uniform", target_ke=1e-9, target_kd=0.0, limit_lower=-10.0,
                     limit_upper=10.0, gravity_compensation=False, base_pose=(0, 0, 0, 0, 0, 0, 1))  # fmt: skip
    model = build_model(spec, 1, "cpu")
    model.joint_target_ke.zero_()
    solver = SolverChain(model, substeps=10)
    state, control = model.state(), model.control()
    state.joint_q.assign(np.full(6, 0.3, dtype=np.float32))
    ref = ChainReference(model, 0, 6)
    g = np.array([0.0, 0.0, -9.81])

    def energy():
        q, qd = state.joint_q.numpy().astype(np.float64), state.joint_qd.numpy().astype(np.float64)
        height = sum(ref.mass[b] * -(g @ c) for b, (c, *_rest) in enumerate(ref.jacobians(q)))
        return 0.5 * qd @ ref.mass_matrix(q) @ qd + height

    e0 = energy()
    swing = []
    for _ in range(100):  # 2 s at 50 Hz, 10 substeps of 2 ms
        solver.step(state, state, control, None, 0.02)
        swing.append(np.abs(state.joint_qd.numpy()).max())
    assert max(swing) > 1.0  # it really swings
    scale = sum(ref.mass) * 9.81 * 0.6  # weight x chain length
    assert abs(energy() - e0) < 0.02 * scale


def test_implicit_drive_is_stable_where_explicit_would_not_be():
    """ke dt^2 / I far above Featherstone's explicit bound (4): the chain still settles on its target."""
    spec = SnakeSpec(n=2, k=6, gain_profile="uniform", target_ke=2000.0, target_kd=20.0, armature=0.0,
                     solver="chain", substeps=2)  # fmt: skip
    sim = Sim(spec, 2, "cpu")
    assert spec.target_ke * (sim.sim_dt**2) / spec.tip_inertia() > 4.0
    sim.command.fill_(0.3)
    for _ in range(150):
        sim.step()
    assert torch.isfinite(sim.joint_q).all()
    assert_allclose(sim.joint_q.numpy(), 0.3, atol=0.01)


@pytest.mark.parametrize("spec", [
    # The decoupled snake even under full-speed targets; the servo snake at its own slew limit (under full-speed
    # targets its carried folds whip joints up to 0.17 rad past the soft limit spring: measured, docs §11).
    SnakeSpec.variant("inertia_armature", n=2, solver="chain", max_target_rate=1e3),
    SnakeSpec(n=2, k=6, solver="chain"),
], ids=["inertia_armature_full_speed", "servo_default_rate"])
def test_limits_hold_under_bang_bang_targets(spec):
    sim = Sim(spec, 8, "cpu")
    g = torch.Generator().manual_seed(0)
    worst = 0.0
    for t in range(200):
        if t % 5 == 0:  # jump between the extremes
            sim.command.copy_(torch.where(torch.rand(8, spec.dof, generator=g) < 0.5, -10.0, 10.0))
        sim.step()
        worst = max(worst, float(sim.joint_q.abs().max()))
    assert torch.isfinite(sim.joint_q).all()
    assert worst < spec.limit_upper + 0.05  # the limit spring holds within 3 degrees


def test_sim_with_chain_solver_matches_eval_fk_and_fold_frames(device):
    spec = SnakeSpec(n=2, k=6, solver="chain")
    sim = Sim(spec, 3, device)
    sim.command.fill_(0.4)
    for _ in range(5):
        sim.step()
    fk = sim.model.state()
    newton.eval_fk(sim.model, sim.state_0.joint_q, sim.state_0.joint_qd, fk)
    assert_allclose(sim.body_q.cpu().numpy().reshape(-1, 7), fk.body_q.numpy(), atol=2e-6)
    assert float(sim.joint_qd.abs().max()) > 0.1  # it moved


def test_refuses_models_that_are_not_serial_revolute_chains():
    b = newton.ModelBuilder()
    l0, l1, l2 = b.add_link(), b.add_link(), b.add_link()
    for link in (l0, l1, l2):
        b.add_shape_sphere(link, radius=0.05)
    j0 = b.add_joint_revolute(parent=-1, child=l0, axis=wp.vec3(0.0, 0.0, 1.0))
    j1 = b.add_joint_revolute(parent=l0, child=l1, axis=wp.vec3(0.0, 0.0, 1.0))
    j2 = b.add_joint_revolute(parent=l0, child=l2, axis=wp.vec3(0.0, 0.0, 1.0))  # a branch
    b.add_articulation([j0, j1, j2])
    with pytest.raises(ChainModelError, match="joint 2 hangs from body 0"):
        SolverChain(b.finalize(device="cpu"))
    b = newton.ModelBuilder()
    link = b.add_link()
    b.add_shape_sphere(link, radius=0.05)
    b.add_articulation([b.add_joint_prismatic(parent=-1, child=link)])
    with pytest.raises(ChainModelError, match="PRISMATIC"):
        SolverChain(b.finalize(device="cpu"))
    with pytest.raises(ValueError, match="substeps"):
        SolverChain(build_model(SnakeSpec(n=1), 1, "cpu"), substeps=0)
    for theta in (0.4, 1.5, "0.6", True):
        with pytest.raises(ValueError, match=r"SolverChain.theta: got .*, allowed: a number in \[0.5, 1\]"):
            SolverChain(build_model(SnakeSpec(n=1), 1, "cpu"), theta=theta)


def test_spec_accepts_chain_and_odd_substeps():
    spec = SnakeSpec(solver="chain", substeps=3)
    assert spec.resolved_solver("cpu") == "chain" and spec.resolved_substeps("cpu") == 3
    assert SnakeSpec(solver="chain").resolved_substeps("cpu") == 5  # servo armature, theta: the coupled folds
    assert SnakeSpec(solver="chain", integrator="midpoint").resolved_substeps("cpu") == 8  # saved runs keep theirs
    assert SnakeSpec.variant("inertia_armature", solver="chain").resolved_substeps("cpu") == 2
    sim = Sim(spec, 1, "cpu")
    sim.step()
    assert math.isfinite(float(sim.joint_q.sum()))


def test_default_substeps_follow_a_second_solvers_trajectory():
    """Against Newton's MuJoCo solver at 0.5 ms (an independent implementation), 1 s of random targets on the
    default 2-fold servo snake: the chain solver at its default substeps stays within what docs/physics.md
    measured over 4 s (10 mrad max, theta at 5 substeps; 7 mrad here), with margin. Running 1 of its 5 substeps
    (each dt/5) fails this test (27 mrad) and the two single-joint oscillator tests, and passes the rest (checked)."""
    from modsnake_warp.bench.checks import trajectory

    spec = SnakeSpec(n=2)
    ref_q, _ = trajectory(spec.replace(solver="mujoco", substeps=40), 4, 50, 25)
    q, _ = trajectory(spec.replace(solver="chain"), 4, 50, 25)
    dev = float((q - ref_q).abs().max())
    assert dev < 0.012, f"chain solver {1e3 * dev:.1f} mrad from fine-step MuJoCo"


def test_each_world_falls_under_its_own_gravity(device):
    """Per-world gravity (Newton's model.gravity [worlds + 1], the last entry the global one): every chain's
    accelerations match the Lagrangian reference under its own world's gravity."""
    rng = np.random.default_rng(7)
    model = random_chain_model(rng, links=5, worlds=3, device=device)
    g = np.array([[0.0, 0.0, -9.81], [0.0, 0.0, -1.62], [3.0, 0.0, -5.0], [0.0, 0.0, -9.81]], dtype=np.float32)
    assert model.gravity.shape[0] == len(g)
    model.gravity.assign(g)
    inputs = random_inputs(rng, model)
    got = kernel_qdd(model, inputs, 0.005)
    starts = model.articulation_start.numpy()
    children = model.joint_child.numpy().tolist()
    worlds_of_bodies = model.body_world.numpy().tolist()
    world = [worlds_of_bodies[children[int(s)]] for s in starts[:-1]]
    f64 = {k: v.astype(np.float64) for k, v in inputs.items()}
    params = {k: getattr(model, f"joint_{k}").numpy().astype(np.float64)
              for k in ("target_ke", "target_kd", "limit_lower", "limit_upper", "limit_ke", "limit_kd")}  # fmt: skip
    for a, w in enumerate(world):
        js = slice(int(starts[a]), int(starts[a + 1]))
        tau, diag = drive_terms(f64["q"][js], f64["qd"][js], 0.005, f64["target_q"][js], f64["target_qd"][js],
                                f64["joint_f"][js], *(params[k][js] for k in params))
        want = ChainReference(model, js.start, js.stop - js.start).qdd(f64["q"][js], f64["qd"][js], tau,
                                                                      g[w].astype(np.float64), diag)
        assert_allclose(got[js], want, rtol=1e-4, atol=1e-4 * np.abs(want).max())
    assert sorted(set(world)) == [0, 1, 2]


def test_a_target_past_the_limit_settles_where_drive_and_limit_spring_balance():
    """Gravity off, one revolute chain joint driven to 2.5 rad past a 1.0 rad limit: at rest the drive and the
    limit spring balance, ke (q* - q) = limit_ke (q - limit), q = (ke q* + limit_ke limit) / (ke + limit_ke)
    (analytic). Without the limit spring the joint would sit at q*."""
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    link = b.add_link()
    b.add_shape_box(link, hx=0.1, hy=0.02, hz=0.02, cfg=newton.ModelBuilder.ShapeConfig(density=1000.0,
                                                                                         has_shape_collision=False))
    ke, lke = 100.0, 800.0
    j = b.add_joint_revolute(parent=-1, child=link, axis=wp.vec3(0.0, 0.0, 1.0), target_ke=ke, target_kd=5.0,
                             armature=0.01, limit_lower=-1.0, limit_upper=1.0, limit_ke=lke, limit_kd=5.0)
    b.add_articulation([j])
    model = b.finalize(device="cpu")
    solver = SolverChain(model, substeps=10)
    state, control = model.state(), model.control()
    control.joint_target_q.assign(np.array([2.5], dtype=np.float32))
    for _ in range(300):  # 6 s at 50 Hz
        solver.step(state, state, control, None, 0.02)
    want = (ke * 2.5 + lke * 1.0) / (ke + lke)
    assert abs(float(state.joint_q.numpy()[0]) - want) < 1e-3, (state.joint_q.numpy(), want)
    assert abs(float(state.joint_qd.numpy()[0])) < 1e-3


def spring_joint_model(kv):
    """One box link on a passive joint spring (ks 2, rest 0.5 rad) and damper ``kv`` about its own centre, no drive,
    gravity off; start at q = 0."""
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    link = b.add_link()
    b.add_shape_box(link, hx=0.1, hy=0.02, hz=0.02,
                    cfg=newton.ModelBuilder.ShapeConfig(density=1000.0, has_shape_collision=False))
    j = b.add_joint_revolute(parent=-1, child=link, axis=wp.vec3(0.0, 0.0, 1.0), target_ke=0.0, target_kd=0.0,
                             armature=0.001, limit_lower=-10.0, limit_upper=10.0)
    b.add_articulation([j])
    model = b.finalize(device="cpu")
    model.joint_stiffness.assign(np.array([2.0], dtype=np.float32))
    model.joint_damping.assign(np.array([kv], dtype=np.float32))
    model.joint_rest_q.assign(np.array([0.5], dtype=np.float32))
    return model


def spring_joint_inertia(model) -> float:
    """The joint's inertia in ``spring_joint_model``: the box about its centre, m (a^2 + b^2) / 3 for half-extents
    a, b, plus the armature [kg m^2]."""
    m = float(model.body_mass.numpy()[0])
    return m * (0.1**2 + 0.02**2) / 3.0 + 0.001


def test_the_passive_joint_spring_and_damper_against_an_oscillator():
    """Newton's joint_stiffness / joint_damping / joint_rest_q (no drive, gravity off) on one box link about its
    own centre: undamped, the joint swings about rest_q with period 2 pi sqrt((I_zz + armature) / ks) (I_zz of a
    box, m (a^2 + b^2) / 3 for half-extents a, b); damped, it settles at rest_q."""
    model = spring_joint_model(0.0)
    period = 2.0 * math.pi * math.sqrt(spring_joint_inertia(model) / 2.0)
    solver = SolverChain(model, substeps=8, integrator="midpoint")  # undamped: the period is the spring's
    state, control = model.state(), model.control()
    dt = 0.02
    qs = []
    for _ in range(int(3 * period / dt) + 1):
        solver.step(state, state, control, None, dt)
        qs.append(float(state.joint_q.numpy()[0]))
    x = np.array(qs) - 0.5
    ups = [i + x[i] / (x[i] - x[i + 1]) for i in range(len(x) - 1) if x[i] < 0 <= x[i + 1]]  # upward crossings
    got = (ups[-1] - ups[0]) * dt / (len(ups) - 1)
    assert abs(got / period - 1.0) < 0.01, (got, period)
    assert 0.45 < -x.min() < 0.55  # it swings about rest_q with the start's amplitude (0.5), not decaying
    model = spring_joint_model(0.05)
    solver, state = SolverChain(model, substeps=8), model.state()
    for _ in range(400):
        solver.step(state, state, model.control(), None, dt)
    assert abs(float(state.joint_q.numpy()[0]) - 0.5) < 1e-3


def test_the_default_integrator_loses_energy_on_an_oscillator_as_the_theta_method_does():
    """The passive spring of ``spring_joint_model`` at the default integrator and substeps, 3 periods, against a
    NumPy loop of the theta method on the linear oscillator x'' = -w^2 x (drive at (1 - t) x + t x', x' = x +
    h ((1 - t) v + t v')): the same trajectory, and energy that never grows (midpoint keeps it: checked beside)."""
    spec = SnakeSpec()
    for integrator, t in (("theta", spec.integrator_theta), ("midpoint", 0.5)):
        model = spring_joint_model(0.0)
        w2 = 2.0 / spring_joint_inertia(model)
        sub = spec.resolved_substeps("cpu") if integrator == "theta" else 8
        solver = SolverChain(model, substeps=sub, integrator=integrator, theta=t)
        state, control = model.state(), model.control()
        dt, h = 0.02, 0.02 / sub
        x, v = -0.5, 0.0  # about rest_q = 0.5
        got, want, energy = [], [], []
        for _ in range(int(3 * 2.0 * math.pi / math.sqrt(w2) / dt) + 1):
            solver.step(state, state, control, None, dt)
            got.append(float(state.joint_q.numpy()[0]) - 0.5)
            for _s in range(sub):
                a = -w2 * (x + t * h * v) / (1.0 + t * t * h * h * w2)
                x, v = x + h * v + t * h * h * a, v + h * a
            want.append(x)
            energy.append(0.5 * v * v + 0.5 * w2 * x * x)
        assert_allclose(got, want, atol=2e-3)
        ratio = energy[-1] / energy[0]
        if integrator == "theta":
            assert ratio < 0.999 and all(b <= a * (1 + 1e-9) for a, b in zip(energy, energy[1:]))
        else:
            assert abs(ratio - 1.0) < 1e-3
