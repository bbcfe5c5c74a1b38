"""Sim: the Newton model, its states, control, solver and zero-copy torch views of one batch of snakes."""

from __future__ import annotations

from collections.abc import Callable

import newton
import numpy as np
import torch
import warp as wp

from .builder import GRAVITY, build_model
from .device import resolve_device
from .kernels import launch_clip_joint_targets, launch_compensate_gravity, launch_eval_fold_frames
from .physics import SolverChain
from .spec import SnakeSpec


class Sim:
    """``num_worlds`` independent snakes stepped together at the spec's control rate.

    Torch views (bound once, zero-copy, shapes with W = num_worlds, D = n * k):

    - ``joint_q``, ``joint_qd`` [W, D]: joint angles [rad] and rates [rad/s] of the current state;
    - ``command`` [W, D]: joint targets [rad] written by the caller;
    - ``target`` [W, D]: what the drives track: ``command`` clipped inside the limits and slewed at most
      ``max_target_rate`` (read it, don't write it);
    - ``body_q`` [W, D, 7]: link frames in world (px py pz qx qy qz qw);
    - ``fold_base``, ``fold_tip`` [W, n, 7]: each fold's base and tip frame in world (fold i+1's base is fold
      i's tip), refreshed after every step and reset.

    The same buffers as Warp arrays, for kernels of the envs (read-only except ``command_wp``):
    ``command_wp`` [W*D] float, ``fold_base_wp`` / ``fold_tip_wp`` [W, n] transform, ``joint_q_wp`` /
    ``joint_qd_wp`` [W*D] and ``body_q_wp`` [W*D] transform (the current state's).

    :meth:`add_post_step` registers a callback run after every :meth:`step` (e.g. a recorder).

    The model is built procedurally, or loaded from the USD physics asset ``asset`` (see
    :func:`~modsnake_warp.builder.build_model_from_usd`). One control step (clip the command, ``substeps`` solver steps, fold frames) is captured as one graph where
    the spec allows, so :meth:`step` is a single launch.
    """

    def __init__(self, spec: SnakeSpec, num_worlds: int = 1, device: str = "cpu", asset: str | None = None):
        self.spec = spec
        self.device = resolve_device(device)
        self.num_worlds = num_worlds
        self.solver_name = spec.resolved_solver(self.device)
        self.substeps = spec.resolved_substeps(self.device)
        if spec.graph_capture and self.substeps % 2 and self.solver_name != "chain":  # chain steps in place
            raise ValueError(
                f"SnakeSpec.substeps: resolves to {self.substeps}, allowed: an even number while graph_capture is on"
            )
        spec.check_explicit_stability(self.solver_name, self.substeps)
        self.sim_dt = spec.control_dt / self.substeps

        with wp.ScopedDevice(self.device):
            self.model = build_model(spec, num_worlds, self.device, asset=asset)
            self.solver = self._make_solver()
            self.state_0 = self.model.state()
            self.state_1 = self.model.state()
            self.control = self.model.control()
            newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self.state_0)

            W, D, n = num_worlds, spec.dof, spec.n
            self._command = wp.zeros(W * D, dtype=float)
            self._fold_base = wp.zeros((W, n), dtype=wp.transform)
            self._fold_tip = wp.zeros((W, n), dtype=wp.transform)
            self._reset_mask = wp.zeros(W, dtype=bool)

        # The state pair is swapped inside a control step; an even substep count brings state_0 back, so the
        # views below stay valid (enforced above for captured steps, and done here for uncaptured ones too).
        self.joint_q = wp.to_torch(self.state_0.joint_q).view(W, D)
        self.joint_qd = wp.to_torch(self.state_0.joint_qd).view(W, D)
        self.body_q = wp.to_torch(self.state_0.body_q).view(W, D, 7)
        self.command = wp.to_torch(self._command).view(W, D)
        self.target = wp.to_torch(self.control.joint_target_q).view(W, D)
        self.fold_base = wp.to_torch(self._fold_base).view(W, n, 7)
        self.fold_tip = wp.to_torch(self._fold_tip).view(W, n, 7)
        self._mask_t = wp.to_torch(self._reset_mask)
        self._update_fold_frames()
        self._post_step: list[Callable[[Sim], None]] = []

        self.graph = None
        if spec.graph_capture:
            with wp.ScopedDevice(self.device), wp.ScopedCapture() as capture:
                self._control_step()
            self.graph = capture.graph

    # ------------------------------------------------------------------ Warp buffers for kernels
    @property
    def command_wp(self) -> wp.array:
        """Joint targets [W*D] as the caller writes them (the Warp array behind ``command``)."""
        return self._command

    @property
    def fold_base_wp(self) -> wp.array:
        """Each fold's base frame in world [W, n] (behind ``fold_base``)."""
        return self._fold_base

    @property
    def fold_tip_wp(self) -> wp.array:
        """Each fold's tip frame in world [W, n] (behind ``fold_tip``)."""
        return self._fold_tip

    @property
    def joint_q_wp(self) -> wp.array:
        """Joint angles [W*D] of the current state (behind ``joint_q``)."""
        return self.state_0.joint_q  # pyright: ignore[reportReturnType]  (newton types State arrays Optional)

    @property
    def joint_qd_wp(self) -> wp.array:
        """Joint rates [W*D] of the current state (behind ``joint_qd``)."""
        return self.state_0.joint_qd  # pyright: ignore[reportReturnType]  (newton types State arrays Optional)

    @property
    def body_q_wp(self) -> wp.array:
        """Link frames in world [W*D] of the current state (behind ``body_q``)."""
        return self.state_0.body_q  # pyright: ignore[reportReturnType]  (newton types State arrays Optional)

    # ------------------------------------------------------------------ callbacks
    def add_post_step(self, callback: Callable[[Sim], None]) -> Callable[[], None]:
        """Call ``callback(sim)`` after every control step from now on (after the fold frames are refreshed);
        returns a function that removes it again. Recorders use it to see every control step, also those an env
        runs several of per action."""
        self._post_step.append(callback)
        return lambda: self._post_step.remove(callback)

    # ------------------------------------------------------------------ construction
    def _make_solver(self):
        if self.solver_name == "chain":
            # All substeps inside one launch: step() below calls it once per control step.
            return SolverChain(self.model, substeps=self.substeps, integrator=self.spec.integrator,
                               theta=self.spec.integrator_theta)
        if self.solver_name == "featherstone":
            # Tile GEMM and one mass-matrix update per control step: ~30x faster than the dense default.
            return newton.solvers.SolverFeatherstone(
                self.model, use_tile_gemm=True, update_mass_matrix_interval=self.substeps
            )
        try:
            return newton.solvers.SolverMuJoCo(self.model, use_mujoco_cpu=False, disable_contacts=True)
        except ImportError as e:  # mujoco / mujoco-warp missing
            raise RuntimeError(f"SnakeSpec.solver='mujoco' needs the packages mujoco and mujoco-warp: {e}") from e

    # ------------------------------------------------------------------ stepping
    def _update_fold_frames(self) -> None:
        launch_eval_fold_frames(
            body_q=self.state_0.body_q,
            joint_X_p=self.model.joint_X_p,
            k=self.spec.k,
            link_length=self.spec.link_length,
            fold_base=self._fold_base,
            fold_tip=self._fold_tip,
            device=self.device,
        )

    def _control_step(self) -> None:
        launch_clip_joint_targets(
            command=self._command,
            low=self.spec.target_low,
            high=self.spec.target_high,
            max_delta=self.spec.max_target_rate * self.spec.control_dt,
            joint_target=self.control.joint_target_q,
            device=self.device,
        )
        if self.spec.gravity and self.spec.gravity_compensation:
            # Once per control step: exact at rest, where tracking is judged; cheaper than per substep.
            launch_compensate_gravity(
                body_q=self.state_0.body_q,
                body_com=self.model.body_com,
                body_mass=self.model.body_mass,
                joint_axis=self.model.joint_axis,
                gravity=(0.0, 0.0, -GRAVITY),
                num_worlds=self.num_worlds,
                links_per_world=self.spec.dof,
                joint_f=self.control.joint_f,
                device=self.device,
            )
        if self.solver_name == "chain":  # in place, every substep inside one kernel
            self.solver.step(self.state_0, self.state_0, self.control, None, self.spec.control_dt)
        else:
            for _ in range(self.substeps):
                self.state_0.clear_forces()
                self.solver.step(self.state_0, self.state_1, self.control, None, self.sim_dt)
                self.state_0, self.state_1 = self.state_1, self.state_0
            if self.substeps % 2:  # keep the bound views on the current state
                self.state_1.assign(self.state_0)
                self.state_0, self.state_1 = self.state_1, self.state_0
        self._update_fold_frames()

    def step(self, command: torch.Tensor | None = None) -> None:
        """Advance one control step; ``command`` [W, D] (optional) replaces the joint targets first."""
        if command is not None:
            self.command.copy_(command)
        if self.graph is not None:
            wp.capture_launch(self.graph)
        else:
            with wp.ScopedDevice(self.device):
                self._control_step()
        for callback in self._post_step:
            callback(self)

    # ------------------------------------------------------------------ resets
    def reset(self, worlds, q: torch.Tensor | None = None, qd: torch.Tensor | None = None) -> None:
        """Put the listed worlds at joint angles ``q`` [len(worlds), D] (default 0) at rest; others untouched.

        ``worlds`` is a sequence/tensor of world indices or a bool mask of length W. The command (target) of a
        reset world is set to its new ``q`` so the drives hold the pose.
        """
        mask = self._as_mask(worlds)
        ids = torch.nonzero(mask).flatten()
        if ids.numel() == 0:
            return
        q = torch.zeros(ids.numel(), self.spec.dof, device=self.joint_q.device) if q is None else q
        qd = torch.zeros_like(q) if qd is None else qd
        self.joint_q[ids] = q.to(self.joint_q)
        self.joint_qd[ids] = qd.to(self.joint_qd)
        self.command[ids] = q.to(self.command)
        self.target[ids] = q.to(self.target).clamp(self.spec.target_low, self.spec.target_high)
        self.refresh(mask)

    def refresh(self, mask: torch.Tensor) -> None:
        """After ``joint_q`` / ``joint_qd`` of the worlds in ``mask`` [W] bool were written in place: recompute
        their link frames (forward kinematics) and every fold frame. Other worlds' link frames are untouched."""
        self._mask_t.copy_(mask)
        newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._reset_mask)
        self._update_fold_frames()

    def _as_mask(self, worlds) -> torch.Tensor:
        dev = self._mask_t.device
        t = torch.as_tensor(np.asarray(worlds) if not torch.is_tensor(worlds) else worlds, device=dev)
        if t.dtype == torch.bool:
            if t.shape != (self.num_worlds,):
                raise ValueError(f"reset: bool mask has shape {tuple(t.shape)}, allowed: ({self.num_worlds},)")
            return t
        t = t.long().flatten()
        if t.numel() and (t.min() < 0 or t.max() >= self.num_worlds):
            raise ValueError(f"reset: world index out of range, allowed: 0..{self.num_worlds - 1}")
        mask = torch.zeros(self.num_worlds, dtype=torch.bool, device=dev)
        mask[t] = True
        return mask
