"""Task configuration of the reach environments (episode, actions, observations, rewards, sampling)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .. import validate as v
from ..kernels.theta import DEFAULT_SEGMENT, Anchor, theta_width

#: Upper bounds of ReachConfig's open-ended fields: what a real run could want.
REACH_UPPER_BOUNDS = {
    "episode_s": 60.0,  # [s] (3000 control steps at 50 Hz; evaluation runs whole episodes)
    "episode_fold_scale": 10.0,  # [-]
    "success_threshold": 1.0,  # [m]
    "action_scale": 3.2,  # [rad] (more than the whole joint range per step)
    "action_clip": 100.0,  # [-]
    "qd_scale": 100.0,  # [s]
    "err_scale": 10.0,  # [m]
    "near_goal_radius": 100.0,  # [m]
    "w_distance": 1.0e3, "w_proximity": 1.0e3, "w_progress": 1.0e3, "w_action_rate": 1.0e3,  # [-]
    "proximity_scale": 10.0,  # [m]
    "base_motion": 1.5,  # [rad] (the joints' whole half-range)
    "base_motion_s": 60.0,  # [s]
}


@dataclass(kw_only=True)
class ReachConfig:
    """Reach task settings shared by the local, reuse and flat envs. Validated on construction."""

    episode_s: float = 2.0  # episode length of a one-fold arm; success is judged at its end [s]
    episode_fold_scale: float = 1.0  # each fold beyond the first adds this many episode_s: an n-fold episode lasts
    #                                  episode_s * (1 + (n - 1) * this), 2 s per 0.6 m fold at 1 (the default),
    #                                  a fixed episode at 0. Every method of one n gets the same. Chosen on
    #                                  validation goals, theta = 0 over the pipeline fold: 2 / 4 / 6 folds 93.7 /
    #                                  90.0 / 66.0 % at 2 s, 98.3 / 99.7 / 97.3 % at 1 (docs/lab/layer2.md §21) [-]
    success_threshold: float = 0.02  # tip within this distance of the goal at the end counts as success [m]
    action_mode: str = "delta"  # "delta": target += action_scale * a; "absolute": a in [-1, 1] spans the range
    action_scale: float = 0.1  # joint-target change per unit action and control step (delta mode) [rad]
    action_clip: float = 1.0  # policy outputs are clipped to +-action_clip [-]
    qd_scale: float = 0.1  # joint rates enter the observation times this [s]
    err_scale: float = 0.03  # tanh((goal - tip) / err_scale) observation: resolution near the goal [m]
    goal_q_scale: float = 1.0  # goals: tip at joint angles ~ U(goal_q_scale * target range) [-]
    init_q_scale: float = 0.0  # start poses: joint angles ~ U(init_q_scale * target range); 0 = straight [-]
    near_goal_fraction: float = 0.0  # training curriculum: this share of goals redrawn to lie near the mount [-]
    near_goal_radius: float = 0.35  # "near" for the curriculum [m]
    w_distance: float = 1.0  # reward -w * distance [1/m]
    w_proximity: float = 1.0  # reward w * (1 - tanh(distance / proximity_scale)) [-]
    proximity_scale: float = 0.01  # [m]
    w_progress: float = 0.0  # reward w * (previous distance - distance) [1/m]
    w_action_rate: float = 0.001  # reward -w * |a - a_prev|^2 [-]
    base_motion: float = 0.0  # training only: the fold rides on the tip of a scripted carrier fold (random pose,
    #                           every joint swinging up to this much, then back) instead of a grounded mount; the
    #                           goal stays put in the world. 0 = grounded (see envs.carried_reach) [rad]
    base_motion_s: float = 1.0  # the carrier's swing fades out linearly by this time of the episode [s]
    replay_missed: float = 0.0  # training only, n-fold envs: this share of new episodes re-tries the goal of a recent
    #                             missed episode (a ring buffer of the last num_envs misses, per worker process; a
    #                             new start pose only where init_q_scale > 0: the n-fold tasks start straight), so
    #                             the few goals a near-perfect start misses are seen often enough to learn from.
    #                             Measured on 2 folds: no gain (docs/lab/layer2.md §26, §40 with the detour θ) [-]
    observe_phase: bool = False  # n-fold envs: the global observation ends with the episode's elapsed share t / T in
    #                              [0, 1], so that the value of a fixed-horizon task (success judged at its end) and
    #                              a theta window (ReuseConfig.theta_until) can be told apart in time (Pardo et al.
    #                              2018, "Time Limits in Reinforcement Learning"). Every method of one n gets the same

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise :class:`~modsnake_warp.validate.ConfigError` naming the first bad field."""
        v.positive("ReachConfig.episode_s", self.episode_s)
        v.non_negative("ReachConfig.episode_fold_scale", self.episode_fold_scale)
        v.positive("ReachConfig.success_threshold", self.success_threshold)
        v.one_of("ReachConfig.action_mode", self.action_mode, ("delta", "absolute"))
        v.positive("ReachConfig.action_scale", self.action_scale)
        v.positive("ReachConfig.action_clip", self.action_clip)
        v.positive("ReachConfig.qd_scale", self.qd_scale)
        v.positive("ReachConfig.err_scale", self.err_scale)
        v.in_range("ReachConfig.goal_q_scale", self.goal_q_scale, 0.0, 1.0)
        v.in_range("ReachConfig.init_q_scale", self.init_q_scale, 0.0, 1.0)
        v.in_range("ReachConfig.near_goal_fraction", self.near_goal_fraction, 0.0, 1.0)
        v.positive("ReachConfig.near_goal_radius", self.near_goal_radius)
        for name in ("w_distance", "w_proximity", "w_progress", "w_action_rate"):
            v.non_negative(f"ReachConfig.{name}", getattr(self, name))
        v.positive("ReachConfig.proximity_scale", self.proximity_scale)
        v.non_negative("ReachConfig.base_motion", self.base_motion)
        v.positive("ReachConfig.base_motion_s", self.base_motion_s)
        v.in_range("ReachConfig.replay_missed", self.replay_missed, 0.0, 1.0)
        v.boolean("ReachConfig.observe_phase", self.observe_phase)
        if self.base_motion > 0 and self.base_motion_s > self.episode_s:  # back at rest when the episode is judged
            raise v.ConfigError(f"ReachConfig.base_motion_s: got {self.base_motion_s!r}, allowed: <= episode_s "
                                f"({self.episode_s:g}) while base_motion > 0")
        for name, high in REACH_UPPER_BOUNDS.items():  # typos like episode_s=1e6 fail here, not hours later
            v.at_most(f"ReachConfig.{name}", getattr(self, name), high)

    def held_out(self) -> "ReachConfig":
        """The same task without training-only curricula (near goals, a moving base, replayed misses): what
        held-out evaluation runs."""
        return dataclasses.replace(self, near_goal_fraction=0.0, base_motion=0.0, replay_missed=0.0)

    def episode_seconds(self, n: int = 1) -> float:
        """An n-fold arm's episode length [s]: episode_s * (1 + (n - 1) * episode_fold_scale)."""
        return self.episode_s * (1.0 + (n - 1) * self.episode_fold_scale)

    def episode_steps(self, control_hz: float, n: int = 1) -> int:
        """Control steps per episode of an n-fold arm (at least 1)."""
        return max(1, round(self.episode_seconds(n) * control_hz))

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ReachConfig":
        """Build from :meth:`to_dict` output; unknown keys raise ConfigError."""
        return v.from_dict(cls, d, "ReachConfig")

    @classmethod
    def from_saved(cls, d: dict) -> "ReachConfig":
        """The task a saved run trained on (its config.json's ``reach``): every field must be there, except the
        moving base's, the per-fold episode time, the replayed misses and the phase observation, which runs saved
        before they existed trained without (0, False)."""
        return cls.from_dict(v.saved_fields(cls, d, "ReachConfig", {"base_motion": 0.0, "base_motion_s": 1.0,
                                                                     "episode_fold_scale": 0.0,
                                                                     "replay_missed": 0.0, "observe_phase": False}))


ANCHORS = tuple(a.name.lower() for a in Anchor)  # ReuseConfig.anchor's names of the kernel's Anchor codes
THETA_MODES = ("subgoal", "subgoal_gain", "subgoal_residual", "subgoal_gain_residual")


@dataclass(kw_only=True)
class ReuseConfig:
    """What the global policy's theta holds per fold and how it drives the frozen local policy."""

    theta: str = "subgoal"  # per fold: sub-goal, + gain on the local action, + residual on it. Sub-goal alone
    #                         over the ik_local anchor: 3 numbers per fold, half flat PPO's action (validation,
    #                         CPU, 150 it: 93.5 / 96.3 % on 2 / 4 folds; docs/lab/layer2.md §17)
    anchor: str = "ik_local"  # sub-goal = anchor + offset; "ik_local" (default): fold i's tip of a damped-least-
    #                      squares plan of the whole chain, in fold i's planned base frame, re-planned from the
    #                      measured angles every plan_every control steps, the last fold the goal itself (theta = 0
    #                      on 2 / 4 / 8 folds: 92 / 89 / 33 % against 91 / 52 / 0 % for "elbow", §17); "ik": that
    #                      plan's fold tips fixed in the world, seen from each fold's current base; "goal": the
    #                      global goal seen from the fold (within reach), "split": 1/(folds ahead) of the way to it,
    #                      "elbow": split with segments of at least `segment`, zig-zagging toward near goals,
    #                      "plan": elbow waypoints chained from the mount (fixed in the world while lower folds
    #                      move), "none": the fold's base
    plan_every: int = 1  # "ik" / "ik_local" anchors: re-plan from the measured joint angles every this many control
    #                      steps; 0 = once per episode, from its start pose (ik_local on 4 folds, theta = 0: 89 %
    #                      every step, 22 % once) [-]
    plan_iterations: int = 5  # "ik" / "ik_local": damped-least-squares iterations per plan, each moving the tip at
    #                           most 0.1 m: re-planned every step 5 suffice; a single plan (plan_every 0) needs ~100
    #                           to converge on 8 folds (validation goals: 67 % within 2 cm at 50, 100 % at 100) [-]
    plan_chord: float = 0.0  # "ik" / "ik_local": a null-space term of the plan moves each fold's chord (its tip
    #                          seen from its base) toward this length, the chain's tip unmoved to first order;
    #                          0 = off (the minimum-norm plan spreads the bend evenly: chords near full reach) [m]
    plan_chord_gain: float = 1.0  # gain of that term: rad per plan iteration per (m of chord error * m/rad) [rad/m^2]
    segment: float = DEFAULT_SEGMENT  # the elbow anchor's shortest segment per fold (zero-theta 87 % on 2x6 at 0.4) [m]
    subgoal_scale: float = 0.15  # offset range per axis at theta = +-1 [m]
    gain_scale: float = 0.5  # gain = 1 + gain_scale * theta [-]
    residual_scale: float = 0.5  # residual on the local action = residual_scale * theta [-]
    decimation: int = 1  # control steps per global action; measured on the servo snake (validation, H200, 4096
    #                      worlds, 100 iterations of 3x6): 70 % at 1 against 45 % at 5, 98 % / 93 % on 2x6 [-]
    theta_folds: int = 0  # theta drives only the last this many folds, the ones below it hold theta = 0 (their
    #                       anchor's sub-goal); 0 = every fold, or the last one from theta_last_from folds on. The
    #                       policy's action is (steered folds) * P wide [-]
    theta_last_from: int = 0  # with theta_folds 0: on snakes of this many folds or more theta drives the last fold
    #                           only, on shorter ones every fold; 0 = every fold on any n. The layer-2 preset sets 4
    #                           (validation, over the pipeline's fold: every fold best on 2 and 3 folds, the last
    #                           fold on 6 and 8; docs/lab/layer2.md §29-30) [-]
    theta_until: float = 1.0  # theta acts during this share of an episode's control steps only, the anchors alone
    #                           after it (a detour, then the plan: benchmarks/theta_oracle.py); 1 = the whole
    #                           episode [-]
    w_local: float = 0.1  # weight of the folds' summed local reach terms (the paper's eq. 8) [-]
    taper: float = 0.2  # each fold's local action is scaled by min(1, d / taper), d its tip to its sub-goal; 0 =
    #                     off. The frozen fold policy twitches near its goal, and stacked folds drive each other
    #                     on through it: theta = 0 on 2/3/4 servo folds 90/33/9 % without, 98/93/72 % at 0.2 m
    #                     (validation goals, docs/lab/layer2.md §13) [m]

    def __post_init__(self):
        v.one_of("ReuseConfig.theta", self.theta, THETA_MODES)
        v.one_of("ReuseConfig.anchor", self.anchor, ANCHORS)
        v.positive("ReuseConfig.subgoal_scale", self.subgoal_scale)
        v.positive("ReuseConfig.segment", self.segment)
        v.positive("ReuseConfig.gain_scale", self.gain_scale)
        v.positive("ReuseConfig.residual_scale", self.residual_scale)
        v.int_in_range("ReuseConfig.decimation", self.decimation, 1, 1000)
        v.int_in_range("ReuseConfig.plan_every", self.plan_every, 0, 3000)
        v.int_in_range("ReuseConfig.plan_iterations", self.plan_iterations, 1, 1000)
        v.int_in_range("ReuseConfig.theta_folds", self.theta_folds, 0, 1000)
        v.int_in_range("ReuseConfig.theta_last_from", self.theta_last_from, 0, 1000)
        v.positive("ReuseConfig.theta_until", self.theta_until)
        v.at_most("ReuseConfig.theta_until", self.theta_until, 1.0)
        v.non_negative("ReuseConfig.w_local", self.w_local)
        v.non_negative("ReuseConfig.taper", self.taper)
        v.non_negative("ReuseConfig.plan_chord", self.plan_chord)
        v.non_negative("ReuseConfig.plan_chord_gain", self.plan_chord_gain)
        for name, high in (("subgoal_scale", 10.0), ("segment", 100.0), ("gain_scale", 10.0),
                           ("residual_scale", 10.0), ("w_local", 1.0e3), ("taper", 10.0), ("plan_chord", 100.0),
                           ("plan_chord_gain", 100.0)):  # [m, m, -, -, -, m, m, rad/m^2]
            v.at_most(f"ReuseConfig.{name}", getattr(self, name), high)

    @property
    def has_gain(self) -> bool:
        return "gain" in self.theta

    @property
    def has_residual(self) -> bool:
        return "residual" in self.theta

    @property
    def plans(self) -> bool:
        """Its anchor reads a whole-chain IK plan ("ik", "ik_local")."""
        return self.anchor_code in (Anchor.IK, Anchor.IK_LOCAL)

    @property
    def anchor_code(self) -> Anchor:
        """The kernel's code of :attr:`anchor`."""
        return Anchor[self.anchor.upper()]

    def steered_folds(self, n: int) -> int:
        """How many of an n-fold snake's folds theta drives (the last ones): theta_folds, else 1 from
        theta_last_from folds on, else n; ConfigError past n."""
        if self.theta_folds > n:
            raise v.ConfigError(f"ReuseConfig.theta_folds: got {self.theta_folds} on {n} folds, allowed: 0..{n}")
        if self.theta_folds:
            return self.theta_folds
        return 1 if 0 < self.theta_last_from <= n else n

    def theta_per_fold(self, k: int) -> int:
        """Numbers of theta per fold: 3 (sub-goal) + 1 (gain) + k (residual), as enabled."""
        return theta_width(k, self.has_gain, self.has_residual)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ReuseConfig":
        """Build from a (partial) dict, the defaults filling the rest; unknown keys raise ConfigError."""
        return v.from_dict(cls, d, "ReuseConfig")

    @classmethod
    def from_saved(cls, d: dict) -> "ReuseConfig":
        """The config a saved run trained with (its config.json's ``reuse``, written in full by every run): every
        field must be there, except those runs saved before they existed did without: ``taper`` (they ran with
        taper 0, not today's default), the plan's settings (they had no planning anchor) and where theta acts (every
        fold, the whole episode)."""
        return cls.from_dict(v.saved_fields(cls, d, "ReuseConfig", {"taper": 0.0, "plan_every": 1,
                                                                     "plan_iterations": 5, "plan_chord": 0.0,
                                                                     "plan_chord_gain": 1.0, "theta_folds": 0,
                                                                     "theta_last_from": 0, "theta_until": 1.0}))
