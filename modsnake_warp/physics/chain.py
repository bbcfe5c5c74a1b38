"""SolverChain: Newton models made of serial chains of revolute joints, stepped by one Warp kernel launch."""

from __future__ import annotations

import newton
import numpy as np
import warp as wp

from ..kernels.chain import ChainScratch, launch_step_chains
from ..spec import CHAIN_INTEGRATORS

# The kernel's scheme (a1, a2, c2): the drive acts at q + a1 dt qd + a2 dt^2 qdd with velocity qd + a1 dt qdd, and
# the step moves q' = q + dt qd + c2 dt^2 qdd (see kernels/chain.py). Every integrator is the theta method on the
# drive, q' = q + dt ((1 - t) qd + t qd') with the drive at (1 - t) x + t x', so (a1, a2, c2) = (t, t^2, t) and an
# integrator is its weight t of the step's end (None: the solver's ``theta``).
STEP_WEIGHTS = {
    "theta": None,  # t > 1/2 damps stiff modes (|R(inf)| = (1 - t) / t), first order in (t - 1/2)
    "midpoint": 0.5,  # trapezoid on the drive and the positions: second order, no damping
    "euler": 1.0,  # backward Euler on the drive, symplectic Euler on the rest
}
INTEGRATORS = tuple(STEP_WEIGHTS)
assert INTEGRATORS == CHAIN_INTEGRATORS, "SnakeSpec.integrator's choices must be the integrators here"


def scheme(integrator: str, theta: float) -> tuple[float, float, float]:
    """The kernel's (a1, a2, c2) of ``integrator`` (``theta`` is read by ``"theta"`` only)."""
    weight = STEP_WEIGHTS[integrator]
    t = theta if weight is None else weight
    return (t, t * t, t)


# Joint features this solver does not model; a model that uses them is refused rather than simulated wrongly.
_UNSUPPORTED_BELOW = {"joint_effort_limit": 1e5}  # Newton's default is 1e6 (no limit in practice)


class ChainModelError(ValueError):
    """The model is not a set of serial revolute chains this solver can step; the message says what is not."""


class SolverChain:
    """Featherstone's articulated-body algorithm for serial revolute chains, one thread per chain.

    Every articulation of ``model`` must be a serial chain of revolute joints whose first joint hangs from
    the world (parent -1) and whose joint ``i + 1`` hangs from joint ``i``'s child; nothing else may be in
    the model (no free bodies, no other joint types, no contacts: they are ignored). :meth:`step` advances
    ``dt`` in ``substeps`` steps inside one kernel launch, with the PD drive (``joint_target_ke/kd`` towards
    ``control.joint_target_q/qd``), the passive joint spring and damper and the joint-limit spring (past a
    limit; the drive stays on, as a servo's would) integrated implicitly, armature on the diagonal, gravity of
    the chain's world and ``control.joint_f`` explicitly (see :mod:`modsnake_warp.kernels.chain`). Effort and
    velocity limits and ``state.body_f`` are not applied.

    Args:
        model: the Newton model.
        substeps: integration steps per :meth:`step` call [-]; 2 at 50 Hz control (10 ms) is within 8 mrad of
            Newton's MuJoCo solver at 0.5 ms on the 2x6 snake (measured; MuJoCo at its default 5 ms: 22 mrad).
        integrator: ``"theta"`` (the theta method on the drive and the positions, weight ``theta`` on the step's
            end), ``"midpoint"`` (theta = 1/2: trapezoidal, second order, undamped) or ``"euler"`` (theta = 1:
            backward Euler on the drive, first order).
        theta: the ``"theta"`` integrator's weight, in [0.5, 1] [-].
    """

    def __init__(self, model: newton.Model, substeps: int = 2, integrator: str = "theta", theta: float = 0.6):
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"SolverChain.substeps: got {substeps!r}, allowed: an integer >= 1")
        if integrator not in INTEGRATORS:
            raise ValueError(f"SolverChain.integrator: got {integrator!r}, allowed: {INTEGRATORS}")
        if isinstance(theta, bool) or not isinstance(theta, (int, float)) or not 0.5 <= theta <= 1.0:
            raise ValueError(f"SolverChain.theta: got {theta!r}, allowed: a number in [0.5, 1]")
        self.integrator = integrator
        self.scheme = scheme(integrator, float(theta))
        self.model = model
        self.substeps = substeps
        self.device = model.device
        starts = self._chain_starts(model)
        self.num_chains = len(starts) - 1
        self.max_links = int(np.max(np.diff(starts))) if self.num_chains else 0
        self.chain_start = wp.array(starts, dtype=int, device=self.device)
        self.scratch = ChainScratch(self.num_chains, self.max_links, self.device)
        self.qdd = wp.zeros(model.joint_dof_count, dtype=float, device=self.device)
        self._default_control = None

    # ------------------------------------------------------------------ model checks
    @staticmethod
    def _chain_starts(model) -> np.ndarray:
        """Joint index where each chain starts (plus the end); raises ChainModelError for other models."""
        J = model.joint_count
        if J == 0:
            raise ChainModelError("SolverChain: the model has no joints, allowed: serial chains of revolute joints")
        jtype = model.joint_type.numpy()
        if np.any(jtype != int(newton.JointType.REVOLUTE)):
            bad = int(np.flatnonzero(jtype != int(newton.JointType.REVOLUTE))[0])
            raise ChainModelError(
                f"SolverChain: joint {bad} has type {newton.JointType(int(jtype[bad])).name}, allowed: REVOLUTE only"
            )
        if model.body_count != J:
            raise ChainModelError(
                f"SolverChain: {model.body_count} bodies for {J} joints, allowed: one body per joint (no free bodies)"
            )
        ar = np.arange(J)
        if not (np.array_equal(model.joint_q_start.numpy()[:J], ar) and np.array_equal(model.joint_qd_start.numpy()[:J], ar)):
            raise ChainModelError("SolverChain: joint coordinates are not one per joint in order, allowed: revolute chains")
        starts = model.articulation_start.numpy().astype(np.int64)
        if starts.size < 2 or starts[0] != 0 or starts[-1] != J:
            raise ChainModelError("SolverChain: every joint must belong to an articulation (ModelBuilder.add_articulation)")
        parent, child = model.joint_parent.numpy(), model.joint_child.numpy()
        for a in range(starts.size - 1):
            lo, hi = int(starts[a]), int(starts[a + 1])
            if parent[lo] != -1:
                raise ChainModelError(f"SolverChain: articulation {a} starts at joint {lo} whose parent is body "
                                      f"{parent[lo]}, allowed: a chain grounded on the world (parent -1)")
            for j in range(lo + 1, hi):
                if parent[j] != child[j - 1]:
                    raise ChainModelError(
                        f"SolverChain: joint {j} hangs from body {parent[j]}, allowed: the previous joint's child "
                        f"{child[j - 1]} (a serial chain)"
                    )
        for name, floor in _UNSUPPORTED_BELOW.items():
            vals = getattr(model, name).numpy()
            if vals.size and float(vals.min()) < floor:
                raise ChainModelError(f"SolverChain: model.{name} has {float(vals.min()):g}, allowed: >= {floor:g} "
                                      "(this solver does not apply it)")
        return starts

    # ------------------------------------------------------------------ stepping
    def step(self, state_in, state_out, control, contacts, dt: float) -> None:
        """Advance ``dt`` [s] from ``state_in`` to ``state_out`` (they may be the same State) in
        :attr:`substeps` steps; ``contacts`` is ignored (chains have none)."""
        self._launch(state_in, state_out, control, self.substeps, dt / self.substeps)

    def eval_qdd(self, state, control, dt: float = 0.0) -> wp.array:
        """The joint accelerations [rad/s^2] at ``state`` (drive terms implicit over ``dt``; 0 = plain forward
        dynamics), in :attr:`qdd` [J]; ``state`` is left as it is. For tests and analysis."""
        self._launch(state, state, control, 0, dt)
        return self.qdd

    def _launch(self, state_in, state_out, control, substeps: int, dt: float) -> None:
        """``substeps`` steps of ``dt`` [s]; 0 substeps: the accelerations at ``state_in`` alone."""
        if control is None:  # Newton solvers accept None: no targets, no forces
            if self._default_control is None:
                self._default_control = self.model.control()
            control = self._default_control
        launch_step_chains(
            model=self.model,
            chain_start=self.chain_start,
            scratch=self.scratch,
            substeps=substeps,
            dt=dt,
            scheme=self.scheme,
            joint_q_in=state_in.joint_q,
            joint_qd_in=state_in.joint_qd,
            joint_target_q=control.joint_target_q,
            joint_target_qd=control.joint_target_qd,
            joint_f=control.joint_f,
            qdd=self.qdd,
            joint_q=state_out.joint_q,
            joint_qd=state_out.joint_qd,
            body_q=state_out.body_q,
            body_qd=state_out.body_qd,
        )

    def notify_model_changed(self, flags: int = 0) -> None:
        """Model arrays are read at every step; nothing is cached to refresh."""
