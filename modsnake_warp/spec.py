"""SnakeSpec: the geometry, limits, gains and solver settings of an n-fold serpentine arm.

A snake is a chain of ``n`` identical folds of ``k`` revolute joints each. Every link is a capsule of
length ``link_length`` along its own +x axis; joint ``j`` sits at the base of link ``j`` and rotates it about
the axis ``axis_pattern[j % len(axis_pattern)]`` (cycled *within* each fold, so every fold is identical).
The tip frame of fold ``i`` (the end of its last link) is the base frame of fold ``i + 1``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from . import validate as v
from .validate import ConfigError

SOLVERS = ("auto", "featherstone", "mujoco", "chain")
#: The chain solver's integrators (modsnake_warp.physics.chain.STEP_WEIGHTS).
CHAIN_INTEGRATORS = ("theta", "midpoint", "euler")
GAIN_PROFILES = ("uniform", "inertia_armature", "servo")
#: Old names of gain profiles, read as today's (policy directories saved before the rename load unchanged).
GAIN_PROFILE_ALIASES = {"inertia": "inertia_armature"}
#: Named snakes: SnakeSpec overrides. "servo" is the default (geared-servo armature, the folds feel each other);
#: "inertia_armature" is the snake of the project's first results (armature scaled with the gains, 17.6 kg m^2
#: at the base of a 2x6 snake: the folds hardly feel each other).
SNAKE_VARIANTS = {
    "servo": {},
    "inertia_armature": {"gain_profile": "inertia_armature", "armature": 0.01},
}
AXES = ("x", "y", "z")
DEFAULT_SUBSTEPS = {"featherstone": 10, "mujoco": 4, "chain": 2}
# The chain solver with servo armature: the folds' coupled fast modes need shorter steps from 3 folds on
# (midpoint, measured against MuJoCo at 0.5 ms, 3x6, armature 0.05: 335 / 57 / 10 mrad at 2 / 4 / 8 substeps;
# MuJoCo at its default 4: 30 mrad). The theta integrator (0.6) damps those modes and is within MuJoCo's default
# error on 2, 4 and 8 folds from 5 substeps on (docs/physics.md). Per integrator, so that a saved run that left
# substeps at None keeps the substeps it trained with. The inertia profile is within the bound at 2 up to 4x6
# (15.5 mrad; MuJoCo 22).
CHAIN_SERVO_SUBSTEPS = {"theta": 5, "midpoint": 8, "euler": 8}
#: Upper bounds a real run could want (a serpentine arm of up to 64 x 64 joints, a controller of up to 1 kHz);
#: a value past them is a typo that would otherwise hang (control_hz=1e9: 2e9 steps per episode) or run out of
#: memory. [-, -, -]
MAX_FOLDS, MAX_JOINTS_PER_FOLD, MAX_SUBSTEPS = 64, 64, 1000
UPPER_BOUNDS = {
    "link_length": 10.0,  # [m]
    "link_radius": 1.0,  # [m]
    "link_density": 1.0e5,  # [kg/m^3] (osmium is 2.3e4)
    "max_target_rate": 1.0e3,  # [rad/s]
    "target_ke": 1.0e7,  # [N m / rad]
    "target_kd": 1.0e5,  # [N m s / rad]
    "limit_ke": 1.0e8,  # [N m / rad]
    "limit_kd": 1.0e6,  # [N m s / rad]
    "armature": 1.0e3,  # [kg m^2]
    "control_hz": 1.0e3,  # [Hz]
}
#: Featherstone's explicit drive: largest target_kd * dt / I and limit_kd * dt / I accepted. Measured with
#: benchmarks/stability.py (docs/benchmarks.md): the smallest drive ratio that went NaN was 1.78, the smallest limit
#: ratio that went NaN with the drive ratio below its bound 2.43 (joints that lag into their limits, uniform gains).
DRIVE_KD_RATIO_MAX = 1.75
LIMIT_KD_RATIO_MAX = 2.3


class SpecError(ConfigError):
    """A SnakeSpec value is out of its allowed range; the message names the field and the range."""


def _upright() -> tuple[float, ...]:
    # Rotate the fold's +x (the link direction) onto world +z: the arm stands up from its mount.
    s = math.sqrt(0.5)
    return (0.0, 0.0, 0.0, 0.0, -s, 0.0, s)


@dataclass(kw_only=True)
class SnakeSpec:
    """Everything that defines the simulated snake. Validated on construction (raises :class:`SpecError`)."""

    n: int = 2  # number of folds [-]
    k: int = 6  # revolute joints per fold [-]
    link_length: float = 0.1  # capsule length along the link's +x, joint to joint [m]
    link_radius: float = 0.02  # capsule radius [m]
    link_density: float = 1000.0  # link material density [kg/m^3]
    axis_pattern: tuple[str, ...] = ("z", "y")  # joint axes in the link frame, cycled within a fold (yaw, pitch)
    limit_lower: float = -1.5  # joint lower limit [rad]
    limit_upper: float = 1.5  # joint upper limit [rad]
    target_margin: float = 0.05  # targets are clipped this far inside the limits (drives chatter past them) [rad]
    max_target_rate: float = 10.0  # drive targets slew at most this fast; big jumps whip the chain to NaN [rad/s]
    target_ke: float = 200.0  # PD position gain [N m / rad]
    gain_profile: str = "servo"  # "servo" (same armature everywhere, gains scaled by load) | "inertia_armature" |
    #                              "uniform" (target_ke/kd everywhere): see joint_gains()
    target_kd: float = 8.0  # PD velocity gain (4 leaves the base joint ringing past 2 s) [N m s / rad]
    limit_ke: float = 1000.0  # joint-limit spring; Newton's 1e4 is unstable at dt 2 ms on the tip link [N m / rad]
    limit_kd: float = 10.0  # joint-limit damper [N m s / rad]
    armature: float = 0.05  # joint armature: a geared servo's reflected rotor inertia (real ones: <= 0.1); the
    #                         "inertia_armature" profile scales it with the gains; Featherstone needs > 0 [kg m^2]
    base_pose: tuple[float, ...] = field(default_factory=_upright)  # mount (px, py, pz, qx, qy, qz, qw) [m, -]
    gravity: bool = True  # gravity along world -z on or off
    gravity_compensation: bool = True  # feed-forward joint torques that hold the links' weight (as real arms do)
    solver: str = "auto"  # "chain" (ours) | "featherstone" | "mujoco" (Newton's) | "auto" (= chain)
    substeps: int | None = None  # physics substeps per control step; None = 10 featherstone, 4 mujoco, 2 chain
    #                             (servo: 5 theta, 8 midpoint / euler) [-]
    integrator: str = "theta"  # the chain solver's: "theta" (the drive and the positions weighted integrator_theta
    #                            towards the step's end: L-stable enough to damp the coupled folds' stiff modes),
    #                            "midpoint" (theta = 1/2, trapezoid) or "euler" (backward Euler on the drive,
    #                            symplectic Euler on the rest). Against MuJoCo at 0.5 ms, 4 s of random targets, RMS
    #                            joint error on 2 / 4 / 8 folds: theta 0.6 at 5 substeps 2.2 / 2.7 / 5.2 mrad,
    #                            midpoint at 8 0.77 / 1.7 / 38, euler at 8 5.2 / 5.4 / 6.8, MuJoCo at its default 4
    #                            7.2 / 7.5 / 9.9 (docs/physics.md); other solvers ignore it
    integrator_theta: float = 0.6  # the "theta" integrator's weight of the step's end, 0.5 (midpoint) .. 1 (euler) [-]
    control_hz: float = 50.0  # control rate [Hz]
    graph_capture: bool = True  # capture one control step as a CUDA/CPU graph (needs an even substep count)

    def __post_init__(self):
        self.gain_profile = GAIN_PROFILE_ALIASES.get(self.gain_profile, self.gain_profile)
        self.axis_pattern = tuple(self.axis_pattern)
        self.base_pose = tuple(self.base_pose)
        self.base_pose = tuple(float(x) if isinstance(x, int) and not isinstance(x, bool) else x for x in self.base_pose)
        try:
            self.validate()
        except SpecError:
            raise
        except ConfigError as e:  # from the shared checks: keep one error type for the spec
            raise SpecError(str(e)) from None

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Raise :class:`SpecError` naming the first field that is out of range."""
        v.int_in_range("SnakeSpec.n", self.n, 1, MAX_FOLDS)
        v.int_in_range("SnakeSpec.k", self.k, 1, MAX_JOINTS_PER_FOLD)
        for name, high in UPPER_BOUNDS.items():  # an upper bound on every rate, size and gain (typos like 1e9)
            v.finite(f"SnakeSpec.{name}", getattr(self, name))
            v.at_most(f"SnakeSpec.{name}", getattr(self, name), high)
        v.positive("SnakeSpec.link_length", self.link_length)
        v.positive("SnakeSpec.link_radius", self.link_radius)
        v.positive("SnakeSpec.link_density", self.link_density)
        if len(self.axis_pattern) < 1 or any(a not in AXES for a in self.axis_pattern):
            raise SpecError(f"SnakeSpec.axis_pattern: got {self.axis_pattern!r}, allowed: a non-empty tuple of {AXES}")
        v.finite("SnakeSpec.limit_lower", self.limit_lower)
        v.finite("SnakeSpec.limit_upper", self.limit_upper)
        if not self.limit_lower < self.limit_upper:
            raise SpecError(
                f"SnakeSpec.limit_lower: got {self.limit_lower} >= limit_upper {self.limit_upper}, "
                "allowed: limit_lower < limit_upper"
            )
        half = 0.5 * (self.limit_upper - self.limit_lower)
        v.finite("SnakeSpec.target_margin", self.target_margin)
        if not 0.0 <= self.target_margin < half:
            raise SpecError(f"SnakeSpec.target_margin: got {self.target_margin}, allowed: [0, {half:g})")
        v.positive("SnakeSpec.max_target_rate", self.max_target_rate)
        v.positive("SnakeSpec.target_ke", self.target_ke)
        v.non_negative("SnakeSpec.target_kd", self.target_kd)
        if self.gain_profile not in GAIN_PROFILES:
            raise SpecError(f"SnakeSpec.gain_profile: got {self.gain_profile!r}, allowed: {GAIN_PROFILES}")
        v.positive("SnakeSpec.limit_ke", self.limit_ke)
        v.non_negative("SnakeSpec.limit_kd", self.limit_kd)
        v.non_negative("SnakeSpec.armature", self.armature)
        if len(self.base_pose) != 7 or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in self.base_pose
        ):
            raise SpecError(f"SnakeSpec.base_pose: got {self.base_pose!r}, allowed: 7 finite floats (px py pz qx qy qz qw)")
        qn = math.sqrt(sum(v * v for v in self.base_pose[3:]))
        if abs(qn - 1.0) > 1e-4:
            raise SpecError(f"SnakeSpec.base_pose: quaternion norm is {qn:.6f}, allowed: 1 (within 1e-4)")
        for name in ("gravity", "gravity_compensation", "graph_capture"):
            v.boolean(f"SnakeSpec.{name}", getattr(self, name))
        if self.solver not in SOLVERS:
            raise SpecError(f"SnakeSpec.solver: got {self.solver!r}, allowed: {SOLVERS}")
        if self.integrator not in CHAIN_INTEGRATORS:
            raise SpecError(f"SnakeSpec.integrator: got {self.integrator!r}, allowed: {CHAIN_INTEGRATORS}")
        v.in_range("SnakeSpec.integrator_theta", self.integrator_theta, 0.5, 1.0)
        if self.substeps is not None:
            v.int_in_range("SnakeSpec.substeps", self.substeps, 1, MAX_SUBSTEPS)
            if self.graph_capture and self.substeps % 2 and self.resolved_solver("cpu") != "chain":  # chain: in place
                raise SpecError(
                    f"SnakeSpec.substeps: got {self.substeps}, allowed: an even number >= 2 while graph_capture "
                    "is on (the two state buffers must line up after a control step)"
                )
        v.positive("SnakeSpec.control_hz", self.control_hz)

    # ------------------------------------------------------------------ derived values
    @property
    def dof(self) -> int:
        """Joints (and links) in the whole snake, ``n * k``."""
        return self.n * self.k

    def axis_of(self, joint_in_fold: int) -> str:
        """The axis letter of joint ``joint_in_fold`` (0..k-1) of any fold."""
        return self.axis_pattern[joint_in_fold % len(self.axis_pattern)]

    def resolved_solver(self, device: str) -> str:
        """The solver actually used on ``device``: "auto" is the chain solver on every device (measured: 6x
        Newton's Featherstone on this CPU, 12x Newton's MuJoCo on an H100, and closer to a fine-step reference
        than either; docs/lab/physics.md §9, docs/lab/time.md §10)."""
        if self.solver != "auto":
            return self.solver
        return "chain"

    def resolved_substeps(self, device: str) -> int:
        """Substeps per control step for the solver used on ``device`` (the chain solver takes
        ``CHAIN_SERVO_SUBSTEPS[integrator]`` with the servo gain profile)."""
        if self.substeps is not None:
            return self.substeps
        solver = self.resolved_solver(device)
        if solver == "chain" and self.gain_profile == "servo":
            return CHAIN_SERVO_SUBSTEPS[self.integrator]
        return DEFAULT_SUBSTEPS[solver]

    @property
    def control_dt(self) -> float:
        """Duration of one control step [s]."""
        return 1.0 / self.control_hz

    @property
    def target_low(self) -> float:
        """Lowest joint target the drives receive [rad]."""
        return self.limit_lower + self.target_margin

    @property
    def target_high(self) -> float:
        """Highest joint target the drives receive [rad]."""
        return self.limit_upper - self.target_margin

    def _link_masses(self) -> tuple[float, float]:
        r, L = self.link_radius, self.link_length
        return self.link_density * math.pi * r * r * L, self.link_density * 4.0 / 3.0 * math.pi * r**3

    def carried_inertia(self, joint: int) -> float:
        """Inertia [kg m^2] of the links that joint ``joint`` (0..dof-1) moves, about a bending axis through
        it, with the chain straight (parallel-axis terms; armature not included)."""
        r, L = self.link_radius, self.link_length
        m_cyl, m_sph = self._link_masses()
        m = m_cyl + m_sph
        own = m_cyl * (L * L / 12.0 + r * r / 4.0) + m_sph * 0.4 * r * r  # one link about its centre
        return sum(own + m * ((link - joint) * L + 0.5 * L) ** 2 for link in range(joint, self.dof))

    def joint_scales(self) -> list[float]:
        """Per-joint factor on the gains: 1 everywhere for "uniform"; for "inertia_armature" the joint's carried inertia
        over the last joint's; for "servo" the same with the armature added to both (roll joints: 1)."""
        if self.gain_profile == "uniform":
            return [1.0] * self.dof
        extra = self.armature if self.gain_profile == "servo" else 0.0
        tip = self.carried_inertia(self.dof - 1) + extra
        return [1.0 if self.axis_of(j % self.k) == "x" else (self.carried_inertia(j) + extra) / tip
                for j in range(self.dof)]

    def joint_gains(self) -> list[tuple[float, float, float]]:
        """(ke, kd, armature) of every joint of the snake.

        "uniform": ``(target_ke, target_kd, armature)`` everywhere. "inertia_armature": all three scaled by
        :meth:`joint_scales`, so every joint is a scaled copy of the last one: the same bandwidth and damping
        whether it moves one link or the rest of the snake (bigger drives, with bigger rotors, near the base).
        A fold policy trained standalone then finds the same joint response on every fold of the snake
        (measured: with uniform gains the loaded first fold of a 2x6 snake stalled ~0.1 m from its sub-goals).
        Scaling the armature with the gains keeps Featherstone's explicit drive as stable on every joint as on
        the last (kd*dt/armature unchanged); scaling the gains alone went NaN at the base. The price: the base
        joint's armature is ~19x the links it carries, so a fold hardly feels what it carries.

        "servo": the armature of a geared servo, ``armature`` at every joint, and ke/kd scaled by carried
        inertia + armature (a bigger motor near the base, the same bandwidth everywhere). The folds then feel
        each other; it needs a solver with implicit drives (chain, mujoco).
        """
        scales = self.joint_scales()
        if self.gain_profile == "servo":
            return [(self.target_ke * f, self.target_kd * f, self.armature) for f in scales]
        return [(self.target_ke * f, self.target_kd * f, self.armature * f) for f in scales]

    def tip_inertia(self) -> float:
        """Smallest inertia a joint drive sees: the last link about its own joint, plus armature [kg m^2]."""
        r, L = self.link_radius, self.link_length
        m_cyl, m_sph = self._link_masses()
        # Roll (x) sees only the radius; a bending axis sees the length (cylinder + end caps about the joint).
        roll = 0.5 * m_cyl * r * r + 0.4 * m_sph * r * r
        bend = m_cyl * (L * L / 3.0 + r * r / 4.0) + m_sph * (0.4 * r * r + 0.5 * L * L)
        smallest = roll if "x" in self.axis_pattern else bend
        return self.armature + smallest

    @property
    def featherstone_diverges(self) -> bool:
        """Whether Newton's Featherstone (explicit drives) goes NaN on this snake at any practical substep count:
        the servo profile on 2+ folds. Measured (2026-12-13, 16 worlds, random targets): 2x6 NaN within 3
        control steps at 20 substeps, stable at 40; 3x6 and 4x6 NaN in the first control step even at 80. The
        folds' coupled fast modes, not the tip ratios of :meth:`check_explicit_stability`, break the drive."""
        return self.gain_profile == "servo" and self.n >= 2

    def check_explicit_stability(self, solver: str, substeps: int) -> None:
        """Featherstone applies the PD drive and the joint-limit spring explicitly: raise :class:`SpecError`
        where it would blow up.

        With I the smallest joint inertia (:meth:`tip_inertia`; the inertia and servo profiles scale the gains
        with the inertia each joint moves, armature included, so every joint has the tip's ratios) and dt the
        physics step, it needs
        ``target_kd * dt / I < DRIVE_KD_RATIO_MAX`` and ``limit_kd * dt / I < LIMIT_KD_RATIO_MAX``. One isolated
        joint would be stable up to 2 for both; the chain's coupling and the drive switching off at a limit make
        it go NaN earlier. The bounds are measured (``benchmarks/stability.py``, docs/benchmarks.md): over
        armature 0.005-0.02, kd 4-16 and both gain profiles, no configuration accepted by them went NaN (the
        default spec at 8 substeps did: ratios 1.89 and 2.36). MuJoCo integrates the drives implicitly and is
        exempt.
        """
        if solver != "featherstone":
            return
        if self.featherstone_diverges:
            raise SpecError(
                "SnakeSpec.solver: 'featherstone' applies the drives explicitly and goes NaN on the servo snake "
                f"of {self.n} folds (its coupled folds; measured), allowed: 'chain' / 'mujoco' / 'auto' here, or "
                "Featherstone on gain_profile='inertia_armature' (SnakeSpec.variant('inertia_armature'))"
            )
        inertia = self.tip_inertia()
        dt = self.control_dt / substeps
        kd_ratio = self.target_kd * dt / inertia
        limit_ratio = self.limit_kd * dt / inertia
        ke_ratio = self.target_ke * dt * dt / inertia
        if kd_ratio >= DRIVE_KD_RATIO_MAX or limit_ratio >= LIMIT_KD_RATIO_MAX or ke_ratio >= 4.0:
            need = math.floor(max(self.target_kd * self.control_dt / (DRIVE_KD_RATIO_MAX * inertia),
                                  self.limit_kd * self.control_dt / (LIMIT_KD_RATIO_MAX * inertia),
                                  self.control_dt * math.sqrt(self.target_ke / (4.0 * inertia)))) + 1
            need += need % 2
            raise SpecError(
                f"SnakeSpec.substeps: {substeps} gives dt={dt * 1e3:.2f} ms, too coarse for Featherstone's explicit "
                f"drive (target_kd*dt/I={kd_ratio:.2f}, allowed < {DRIVE_KD_RATIO_MAX}; limit_kd*dt/I="
                f"{limit_ratio:.2f}, allowed < {LIMIT_KD_RATIO_MAX}); allowed: substeps >= {need}, or more armature"
            )

    def fold(self) -> "SnakeSpec":
        """The spec of one standalone grounded fold (n = 1) with the same geometry."""
        return self.replace(n=1)

    @classmethod
    def variant(cls, name: str, **changes) -> "SnakeSpec":
        """The named snake of :data:`SNAKE_VARIANTS` (``"servo"``, the default, or ``"inertia_armature"``) with
        further fields changed."""
        if name not in SNAKE_VARIANTS:
            raise SpecError(f"snake variant: got {name!r}, allowed: {tuple(SNAKE_VARIANTS)}")
        return cls(**{**SNAKE_VARIANTS[name], **changes})

    def replace(self, **changes) -> "SnakeSpec":
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain-JSON form (round-trips through :meth:`from_dict`)."""
        d = dataclasses.asdict(self)
        d["axis_pattern"] = list(self.axis_pattern)
        d["base_pose"] = list(self.base_pose)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SnakeSpec":
        """Build from :meth:`to_dict` output; unknown keys raise :class:`SpecError`."""
        try:
            return v.from_dict(cls, d, "SnakeSpec")
        except SpecError:
            raise
        except ConfigError as e:
            raise SpecError(str(e)) from None

    @classmethod
    def from_saved(cls, d: dict) -> "SnakeSpec":
        """The snake a saved run trained on (its spec.json, written in full): every field must be there, except
        ``integrator``: runs saved before it existed simulated "midpoint" (and ``integrator_theta``, which only the
        "theta" integrator reads, arrived with it)."""
        try:
            saved = v.saved_fields(cls, d, "SnakeSpec", {"integrator": "midpoint", "integrator_theta": 0.6})
        except ConfigError as e:
            raise SpecError(str(e)) from None
        return cls.from_dict(saved)
