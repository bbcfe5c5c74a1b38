"""How much fold 0 feels what it carries: the share of its joint-space inertia that comes from the other folds.

For each gain profile (``inertia``: armature scaled with the gains, today's default; ``servo``: the same
``armature`` at every joint, gains scaled by carried inertia + armature) and ``--poses`` random poses of the
n-fold snake, the mass matrix M (armature included) is read off the chain solver: with the arm at rest and
gravity off, qdd = M^-1 tau, so M^-1 is the response to unit joint torques. The same is done for fold 0 alone
(n = 1, same joint angles, its own armature). Per fold-0 joint j: share_j = ((M_snake - A_snake)[j, j] -
(M_fold - A_fold)[j, j]) / M_snake[j, j], the part of the inertia that joint j's drive moves (armature
included) which lies in the folds beyond fold 0; also the part of M_snake[j, j] that is armature.

    python benchmarks/coupling.py [--folds 2 3 4] [--poses 8] [--servo-armature 0.05] [--out F.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def mass_matrix_of(spec):
    """A function q [D] -> M(q) [D, D] of ``spec`` (one world), from the chain solver's accelerations under unit
    joint torques; the model (one world per unit torque) is built once."""
    from modsnake_warp.builder import build_model
    from modsnake_warp.physics import SolverChain

    model = build_model(spec.replace(gravity=False), spec.dof, "cpu")
    model.joint_target_ke.zero_()
    model.joint_target_kd.zero_()
    solver = SolverChain(model, substeps=1)
    state, control = model.state(), model.control()
    control.joint_f.assign(np.eye(spec.dof, dtype=np.float32).reshape(-1))

    def mass_matrix(q: np.ndarray) -> np.ndarray:
        state.joint_q.assign(np.tile(q, spec.dof).astype(np.float32))
        minv = solver.eval_qdd(state, control, 0.0).numpy().astype(np.float64).reshape(spec.dof, spec.dof)
        return np.linalg.inv(minv.T)

    return mass_matrix


def coupling(spec, poses: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    k = spec.k
    shares, arm_shares = [], []
    arm = np.array([g[2] for g in spec.joint_gains()])
    arm_fold = np.array([g[2] for g in spec.fold().joint_gains()])
    snake_M, fold_M = mass_matrix_of(spec), mass_matrix_of(spec.fold())
    for _ in range(poses):
        q = rng.uniform(spec.target_low, spec.target_high, spec.dof)
        M = snake_M(q)
        Mf = fold_M(q[:k])
        d, df = np.diag(M)[:k], np.diag(Mf)[:k]
        shares.append(((d - arm[:k]) - (df - arm_fold)) / d)  # links beyond fold 0, over all joint j moves
        arm_shares.append(arm[:k] / d)
    shares, arm_shares = np.array(shares), np.array(arm_shares)
    return {"gain_profile": spec.gain_profile, "armature_param": spec.armature, "n": spec.n, "poses": poses,
            "base_joint_armature": float(arm[0]),
            "carried_share_per_joint": shares.mean(axis=0).round(4).tolist(),
            "carried_share_base_joint": float(shares[:, 0].mean()),
            "carried_share_fold0_mean": float(shares.mean()),
            "armature_share_per_joint": arm_shares.mean(axis=0).round(4).tolist()}


def main():
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--folds", type=int, nargs="+", default=[2, 3, 4])
    p.add_argument("--poses", type=int, default=8)
    p.add_argument("--servo-armature", type=float, default=0.05)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    from modsnake_warp import SnakeSpec
    from modsnake_warp.runtime import quiet_runtime

    quiet_runtime()

    rows = []
    for n in args.folds:
        for spec in (SnakeSpec.variant("inertia_armature", n=n), SnakeSpec(n=n, armature=args.servo_armature)):
            r = coupling(spec, args.poses)
            rows.append(r)
            print(json.dumps(r), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
