"""Global theta -> per-fold sub-goals and modulation of the frozen local policy (layer 2).

Per fold, theta holds ``P = 3 + has_gain + has_residual * k`` numbers in [-1, 1]:
``[sub-goal offset (3), gain (1, optional), residual (k, optional)]``.
"""

from __future__ import annotations

from enum import IntEnum

import warp as wp

# Nothing differentiates through these kernels: skip generating their adjoints (faster compiles).
wp.set_module_options({"enable_backward": False})


class Anchor(IntEnum):
    """Where a fold's sub-goal sits at theta = 0 (theta's offset is added to it); the kernels' anchor code."""

    NONE = 0
    """The fold's own base: theta alone places the sub-goal."""
    GOAL = 1
    """The global goal seen from the fold, pulled inside its reach."""
    SPLIT = 2
    """1 / (folds ahead, this one included) of the way to the global goal."""
    ELBOW = 3
    """As SPLIT with segments of at least ``segment``, zig-zagging toward goals nearer than the folds ahead."""
    PLAN = 4
    """Waypoints chained from the mount: fold j's is the ELBOW step from fold j-1's waypoint (the mount for
    fold 0) toward the goal, in the mount's frame, plus fold j's offset (so an offset moves every waypoint after
    it too). A fold's sub-goal is its waypoint seen from its current base (pulled inside its reach): it stays
    put in the world while the folds below move, instead of swinging with their tips as the other anchors do."""
    IK = 5
    """Waypoints of a whole-chain plan: the fold tips of a damped-least-squares inverse kinematics of all n*k
    joints for the goal (:mod:`modsnake_warp.kernels.ik`), seen from the fold's current base (pulled inside its
    reach), plus the fold's offset. A fold that reaches its waypoint puts the next fold's base where the plan has
    it (its position; the fold may arrive turned otherwise), and the last waypoint is the plan's tip: the goal
    once the plan has converged (ReuseConfig.plan_iterations)."""
    IK_LOCAL = 6
    """The same plan's fold tips each in its fold's *planned* base frame, plus the offset: what the plan asks of
    the fold's own joints, blind to where the folds below actually are (re-planning from the measured angles,
    ReuseConfig.plan_every, closes that loop)."""


# The anchor codes as the kernels see them (Warp kernels take module constants, not the enum).
ANCHOR_NONE = wp.constant(int(Anchor.NONE))
ANCHOR_SPLIT = wp.constant(int(Anchor.SPLIT))
ANCHOR_ELBOW = wp.constant(int(Anchor.ELBOW))
ANCHOR_PLAN = wp.constant(int(Anchor.PLAN))
ANCHOR_IK = wp.constant(int(Anchor.IK))
ANCHOR_IK_LOCAL = wp.constant(int(Anchor.IK_LOCAL))

#: The elbow anchor's shortest segment per fold by default (zero-theta 87 % on 2x6 at 0.4, measured) [m].
DEFAULT_SEGMENT = 0.4


def theta_width(k: int, has_gain: bool, has_residual: bool) -> int:
    """P, the numbers of theta per fold: 3 (sub-goal offset) + 1 (gain) + k (residual), as enabled."""
    return 3 + int(has_gain) + int(has_residual) * k


@wp.func
def clean_theta(r: float):
    """One raw theta entry -> [-1, 1]; NaN -> 0 (before the clamp, which would turn NaN into -1, a full offset)."""
    if wp.isnan(r):
        return 0.0
    return wp.clamp(r, -1.0, 1.0)


@wp.func
def elbow_anchor(g: wp.vec3, m: float, segment: float):
    """g: the goal from a fold's base, in a frame whose +x the zig-zag leans to; m: folds still ahead (this one
    included) -> the elbow anchor: g / m when the goal is at least m segments away, else a zig-zag step of one
    segment that leaves (m - 1) segments to the goal."""
    if m <= 1.0:
        return g
    d = wp.length(g)
    if d <= 1.0e-6:
        return g
    u = g / d
    if d >= m * segment:
        return g / m
    rest = (m - 1.0) * segment
    x = (d * d + segment * segment - rest * rest) / (2.0 * d)
    x = wp.clamp(x, -segment, segment)
    h = wp.sqrt(wp.max(segment * segment - x * x, 0.0))
    side = wp.vec3(1.0, 0.0, 0.0) - u * u[0]
    if wp.length(side) < 1.0e-3:
        side = wp.vec3(0.0, 0.0, 1.0) - u * u[2]
    return x * u + h * wp.normalize(side)


@wp.func
def within_reach(a: wp.vec3, reach: float):
    """a pulled inside the sphere of radius ``reach``."""
    r = wp.length(a)
    if r > reach:
        return a * (reach / r)
    return a


@wp.kernel
def decode_theta(
    raw_theta: wp.array[float],
    fold_base: wp.array2d[wp.transform],
    goal_world: wp.array[wp.vec3],
    waypoint: wp.array2d[wp.vec3],
    P: int,
    k: int,
    has_gain: int,
    has_residual: int,
    anchor_goal: int,
    reach: float,
    segment: float,
    subgoal_scale: float,
    gain_scale: float,
    residual_scale: float,
    theta: wp.array[float],
    subgoal: wp.array2d[wp.vec3],
    gain: wp.array2d[float],
    residual: wp.array[float],
):
    """raw_theta [W*n*P] -> theta [W*n*P] clipped to [-1, 1]; subgoal [W, n] in fold i's base frame =
    anchor + subgoal_scale * theta[0:3] (anchor_goal an Anchor code: NONE the origin; GOAL the world goal seen
    from fold i; SPLIT 1/(n-i) of the way to it; ELBOW see elbow_anchor; pulled inside the fold's reach), for PLAN
    fold i's waypoint chained from the mount (see Anchor.PLAN), for IK waypoint [W, n] (mount frame, read only
    by IK) seen from fold i, for IK_LOCAL waypoint [W, n] as is (fold i's planned base frame); gain [W, n] = 1 + gain_scale * theta[3];
    residual [W*n*k] = residual_scale * theta."""
    env, fold = wp.tid()
    n = fold_base.shape[1]
    row = env * n + fold
    t0 = row * P
    for p in range(P):
        theta[t0 + p] = clean_theta(raw_theta[t0 + p])
    offset = subgoal_scale * wp.vec3(theta[t0], theta[t0 + 1], theta[t0 + 2])
    if anchor_goal == ANCHOR_PLAN:
        # "plan": chain the waypoints from the mount in its own frame (this thread redoes the folds below it:
        # n is small), then see this fold's from its current base.
        mount = fold_base[env, 0]
        goal = wp.transform_point(wp.transform_inverse(mount), goal_world[env])
        w = wp.vec3(0.0)
        for j in range(fold + 1):
            tj = (env * n + j) * P
            step = within_reach(elbow_anchor(goal - w, float(n - j), segment), reach)
            w = w + step + subgoal_scale * wp.vec3(clean_theta(raw_theta[tj]), clean_theta(raw_theta[tj + 1]),
                                                   clean_theta(raw_theta[tj + 2]))
        # Off-plan folds below can leave the waypoint out of this fold's reach: pull it in, as the other anchors.
        subgoal[env, fold] = within_reach(wp.transform_point(wp.transform_inverse(fold_base[env, fold]),
                                                             wp.transform_point(mount, w)), reach)
    elif anchor_goal == ANCHOR_IK:
        mount = fold_base[env, 0]
        seen = wp.transform_point(wp.transform_inverse(fold_base[env, fold]), wp.transform_point(mount, waypoint[env, fold]))
        subgoal[env, fold] = within_reach(seen, reach) + offset
    elif anchor_goal == ANCHOR_IK_LOCAL:
        a = waypoint[env, fold]
        if fold == n - 1:  # the last fold closes the gap: the goal itself, seen from where its base is
            a = wp.transform_point(wp.transform_inverse(fold_base[env, fold]), goal_world[env])
        subgoal[env, fold] = within_reach(a, reach) + offset
    else:
        anchor = wp.vec3(0.0)
        if anchor_goal != ANCHOR_NONE:
            anchor = wp.transform_point(wp.transform_inverse(fold_base[env, fold]), goal_world[env])
            m = float(n - fold)
            if anchor_goal == ANCHOR_SPLIT:
                # "split": share the way among the folds still ahead (this one included): a fold sent its full
                # length leaves the next one a goal near its own base, the local policy's hardest case.
                anchor = anchor / m
            elif anchor_goal == ANCHOR_ELBOW:
                # "elbow": segments of at least `segment` (where the local policy is surest); a goal closer than
                # m segments gets a zig-zag toward the fold's own forward axis (see elbow_anchor).
                anchor = elbow_anchor(anchor, m, segment)
            anchor = within_reach(anchor, reach)
        subgoal[env, fold] = anchor + offset
    g = float(1.0)
    if has_gain != 0:
        g = 1.0 + gain_scale * theta[t0 + 3]
    gain[env, fold] = g
    r0 = t0 + 3 + has_gain
    for j in range(k):
        res = float(0.0)
        if has_residual != 0:
            res = residual_scale * theta[r0 + j]
        residual[row * k + j] = res


@wp.kernel
def modulate_local_actions(
    local_action: wp.array[float],
    gain: wp.array2d[float],
    residual: wp.array[float],
    sub_dist: wp.array2d[float],
    k: int,
    taper: float,
    action: wp.array[float],
):
    """local_action [W*n*k] from the frozen policy -> action [W*n*k] = gain[w, fold] * s * local + residual,
    s = min(1, sub_dist[w, fold] / taper) (taper > 0; else 1), sub_dist [W, n] the fold tip to its sub-goal [m]."""
    tid = wp.tid()
    row = tid // k
    n = gain.shape[1]
    w = row // n
    fold = row % n
    s = float(1.0)
    if taper > 0.0:
        s = wp.min(1.0, sub_dist[w, fold] / taper)
    action[tid] = gain[w, fold] * s * local_action[tid] + residual[tid]


def launch_decode_theta(
    *,
    raw_theta: wp.array,
    fold_base: wp.array2d,
    goal_world: wp.array,
    waypoint: wp.array2d,
    k: int,
    has_gain: bool,
    has_residual: bool,
    anchor_goal: int,
    reach: float,
    subgoal_scale: float,
    gain_scale: float,
    residual_scale: float,
    theta: wp.array,
    subgoal: wp.array2d,
    gain: wp.array2d,
    residual: wp.array,
    segment: float = DEFAULT_SEGMENT,
    device=None,
) -> None:
    """Decode the global policy's theta for every (world, fold); ``anchor_goal`` an :class:`Anchor`,
    ``segment`` [m] the elbow anchor's, ``waypoint`` [W, n] the IK anchor's plan (mount frame; any [W, n]
    array for the other anchors)."""
    P = theta_width(k, has_gain, has_residual)
    wp.launch(
        decode_theta,
        dim=fold_base.shape,
        inputs=[raw_theta, fold_base, goal_world, waypoint, P, k, int(has_gain), int(has_residual), int(anchor_goal), reach,
                segment, subgoal_scale, gain_scale, residual_scale],
        outputs=[theta, subgoal, gain, residual],
        device=device or theta.device,
    )


def launch_modulate_local_actions(
    *, local_action: wp.array, gain: wp.array2d, residual: wp.array, sub_dist: wp.array2d, k: int,
    taper: float = 0.0, action: wp.array, device=None
) -> None:
    """Apply each fold's gain, distance taper (``taper`` [m], 0 = off) and residual to the frozen local policy's
    actions (flat W*n*k)."""
    wp.launch(
        modulate_local_actions,
        dim=local_action.shape[0],
        inputs=[local_action, gain, residual, sub_dist, k, float(taper)],
        outputs=[action],
        device=device or action.device,
    )
