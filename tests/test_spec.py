"""SnakeSpec: defaults, and one clear error naming the field for each bad value."""

import pytest

from modsnake_warp import SnakeSpec, SpecError


def test_defaults():
    s = SnakeSpec()
    assert (s.n, s.k, s.dof) == (2, 6, 12)
    assert s.link_length == 0.1 and s.limit_lower == -1.5 and s.limit_upper == 1.5
    assert s.armature == 0.05 and s.gain_profile == "servo" and s.control_hz == 50.0
    assert s.resolved_solver("cpu") == "chain" and s.resolved_solver("cuda:0") == "chain"
    assert s.replace(solver="featherstone").resolved_solver("cpu") == "featherstone"
    assert s.resolved_substeps("cpu") == 5 and s.resolved_substeps("cuda:0") == 5  # coupled folds: short steps
    assert s.replace(solver="featherstone").resolved_substeps("cpu") == 10
    assert s.replace(solver="mujoco").resolved_substeps("cuda:0") == 4
    assert s.replace(gain_profile="inertia_armature").resolved_substeps("cpu") == 2
    assert s.replace(substeps=4).resolved_substeps("cpu") == 4
    assert [s.axis_of(j) for j in range(6)] == ["z", "y", "z", "y", "z", "y"]


@pytest.mark.parametrize(
    "changes, field, allowed",
    [
        ({"n": 0}, "n", "[1, 64]"),
        ({"k": 0}, "k", "[1, 64]"),
        ({"n": 10**6}, "n", "[1, 64]"),
        ({"n": 1.5}, "n", "integer"),
        ({"k": True}, "k", "integer"),
        ({"link_length": 0.0}, "link_length", "> 0"),
        ({"link_length": -0.1}, "link_length", "> 0"),
        ({"link_radius": float("nan")}, "link_radius", "finite"),
        ({"link_density": 0}, "link_density", "> 0"),
        ({"axis_pattern": ("z", "w")}, "axis_pattern", "('x', 'y', 'z')"),
        ({"axis_pattern": ()}, "axis_pattern", "non-empty"),
        ({"limit_lower": 1.0, "limit_upper": 1.0}, "limit_lower", "limit_lower < limit_upper"),
        ({"limit_lower": 2.0}, "limit_lower", "limit_lower < limit_upper"),
        ({"target_margin": 1.5}, "target_margin", "[0, 1.5)"),
        ({"target_margin": -0.1}, "target_margin", "[0, 1.5)"),
        ({"target_ke": 0.0}, "target_ke", "> 0"),
        ({"target_kd": -1.0}, "target_kd", ">= 0"),
        ({"armature": -0.01}, "armature", ">= 0"),
        ({"gain_profile": "linear"}, "gain_profile", "'inertia_armature'"),
        ({"base_pose": (0, 0, 0)}, "base_pose", "7 finite floats"),
        ({"base_pose": (0, 0, 0, 0, 0, 0, 2)}, "base_pose", "quaternion norm"),
        ({"gravity": "yes"}, "gravity", "True or False"),
        ({"solver": "xpbd"}, "solver", "'featherstone'"),
        ({"substeps": 0}, "substeps", "[1, 1000]"),
        ({"substeps": 10**6}, "substeps", "[1, 1000]"),
        ({"substeps": 5, "solver": "mujoco"}, "substeps", "even"),
        ({"integrator": "rk4"}, "integrator", "'theta'"),
        ({"integrator_theta": 0.4}, "integrator_theta", "[0.5, 1]"),
        ({"integrator_theta": 1.5}, "integrator_theta", "[0.5, 1]"),
        ({"control_hz": 0.0}, "control_hz", "> 0"),
        # Upper bounds: a typo fails at once instead of hanging (control_hz=1e9: 2e9 steps per episode).
        ({"control_hz": 1e9}, "control_hz", "<= 1000"),
        ({"link_length": 1e3}, "link_length", "<= 10"),
        ({"target_ke": 1e12}, "target_ke", "<= 1e+07"),
        ({"max_target_rate": float("inf")}, "max_target_rate", "finite"),
        ({"armature": 1e6}, "armature", "<= 1000"),
    ],
)
def test_bad_values_name_field_and_range(changes, field, allowed):
    with pytest.raises(SpecError) as e:
        SnakeSpec(**changes)
    msg = str(e.value)
    assert f"SnakeSpec.{field}" in msg and allowed in msg
    assert "\n" not in msg


def test_odd_substeps_allowed_without_capture_or_with_the_chain_solver():
    assert SnakeSpec(substeps=5, graph_capture=False, solver="mujoco").resolved_substeps("cpu") == 5
    assert SnakeSpec(substeps=5).resolved_substeps("cpu") == 5  # "auto" is the chain solver: it steps in place


def test_round_trip_and_unknown_key():
    s = SnakeSpec(n=3, k=4, axis_pattern=("y",))
    assert SnakeSpec.from_dict(s.to_dict()) == s
    with pytest.raises(SpecError, match="unknown field.*'folds'"):
        SnakeSpec.from_dict({"folds": 2})


def test_fold_spec_keeps_geometry():
    s = SnakeSpec(n=4, k=5, link_length=0.07).fold()
    assert (s.n, s.k, s.link_length) == (1, 5, 0.07)


def test_snake_variants():
    old = SnakeSpec.variant("inertia_armature")
    assert (old.gain_profile, old.armature) == ("inertia_armature", 0.01)  # the first results' snake
    assert SnakeSpec.variant("servo") == SnakeSpec()
    assert SnakeSpec.variant("inertia_armature", n=3).n == 3
    assert SnakeSpec(gain_profile="inertia") == old.replace(armature=0.05)  # the old name still loads
    with pytest.raises(SpecError, match="snake variant: got 'flywheel', allowed"):
        SnakeSpec.variant("flywheel")


def test_inertia_gain_profile_scales_with_carried_inertia():
    from reference import link_mass

    s = SnakeSpec.variant("inertia_armature")
    m, L = link_mass(s), s.link_length
    # Independent: every link beyond the joint as a point mass at its centre plus a rod of length L (the
    # capsule's own inertia differs from a rod's by terms of order r^2, below 2 % here).
    def carried(j):
        return sum(m * ((i - j) * L + L / 2) ** 2 + m * L * L / 12 for i in range(j, s.dof))

    scales = s.joint_scales()
    assert scales[-1] == 1.0
    for j in (0, 5, 6, 10):
        assert abs(scales[j] - carried(j) / carried(s.dof - 1)) < 0.03 * scales[j]
    ke, kd, arm = s.joint_gains()[0]
    assert (ke, kd, arm) == (200.0 * scales[0], 8.0 * scales[0], 0.01 * scales[0])
    # A fold's joints scale as the snake's last fold: what makes the standalone policy see the same joints.
    assert s.fold().joint_scales() == scales[6:]
    assert SnakeSpec(gain_profile="uniform").joint_gains() == [(200.0, 8.0, 0.05)] * 12


def test_servo_gain_profile_keeps_the_armature_and_scales_the_gains_by_inertia_plus_armature():
    from reference import link_mass

    s = SnakeSpec(gain_profile="servo", armature=0.05)
    m, L = link_mass(s), s.link_length

    def carried(j):  # as above: point mass + rod per link beyond the joint, plus the armature
        return sum(m * ((i - j) * L + L / 2) ** 2 + m * L * L / 12 for i in range(j, s.dof)) + 0.05

    gains = s.joint_gains()
    assert all(arm == 0.05 for _, _, arm in gains)  # a geared servo's rotor, the same at every joint
    assert gains[-1][:2] == (200.0, 8.0)
    for j in (0, 5, 6, 10):
        want = carried(j) / carried(s.dof - 1)
        assert abs(gains[j][0] / 200.0 - want) < 0.03 * want and abs(gains[j][1] / 8.0 - want) < 0.03 * want
