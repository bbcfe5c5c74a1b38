"""Learning curves: held-out success at fixed environment-step intervals while a method trains, and the trend
of its task reward (what `modsnake compare` plots)."""

from __future__ import annotations


class Curve:
    """Records a method's held-out success every ``every`` env steps and, with ``rewards``, its task reward.

    Steps are the method's total env steps: ``offset`` is added to the stage's own count (layer 2 of the reuse
    method starts at layer 1's steps). ``evaluate(policy) -> run_episodes result`` judges one policy on the
    held-out goals; a training stage that gets a Curve without one binds its own held-out env.
    """

    def __init__(self, every: int, episodes: int, *, offset: int = 0, rewards: bool = True, phase: str = "",
                 evaluate=None):
        if every < 1:
            raise ValueError(f"Curve.every: got {every}, allowed: an integer >= 1")
        self.every, self.episodes, self.offset = int(every), int(episodes), int(offset)
        self.record_rewards, self.phase, self.evaluate = rewards, phase, evaluate
        self.points: list[dict] = []  # {"env_steps", "success_rate", "mean_final_distance_m", "train_wall_s", "phase"}
        self.rewards: list[dict] = []  # {"env_steps", "task_reward"}
        self._next = (self.offset // self.every + 1) * self.every
        self._keep: tuple[str, dict] | None = None  # (path, what the run is): see keep_in

    def due(self, stage_steps: int) -> bool:
        """Whether a held-out evaluation is due after ``stage_steps`` steps of this stage."""
        return self.offset + stage_steps >= self._next

    def record(self, stage_steps: int, result: dict, wall_s: float) -> None:
        """Store one evaluation ``result`` (of :func:`~modsnake_warp.evaluate.run_episodes`) and move the mark on."""
        steps = self.offset + int(stage_steps)
        self.points.append({"env_steps": steps, "success_rate": result["success_rate"],
                            "mean_final_distance_m": result["mean_final_distance_m"],
                            "train_wall_s": round(float(wall_s), 2), "phase": self.phase,
                            **({"success_rate_reach_relative": result["success_rate_reach_relative"]}
                               if "success_rate_reach_relative" in result else {})})
        self.mark(stage_steps)

    def mark(self, stage_steps: int) -> None:
        """The next evaluation is due at the first multiple of ``every`` past ``offset + stage_steps``."""
        self._next = ((self.offset + int(stage_steps)) // self.every + 1) * self.every

    def add_reward(self, stage_steps: int, task_reward) -> None:
        """Store the mean per-step task reward of the steps up to ``stage_steps`` (None is ignored)."""
        if self.record_rewards and task_reward is not None:
            self.rewards.append({"env_steps": self.offset + int(stage_steps), "task_reward": float(task_reward)})

    # ------------------------------------------------------------------ PPO stages
    def start(self, policy, wall_s: float = 0.0) -> None:
        """The point before training (step ``offset``)."""
        assert self.evaluate is not None, "Curve.evaluate: unset (the training stage binds one)"
        self.record(0, self.evaluate(policy), wall_s)

    def after_iteration(self, policy, info: dict, last: bool = False) -> None:
        """Called by a PPO stage after each iteration with its ``info``; evaluates when due (and at the ``last``)."""
        self.add_reward(info["env_steps"], info.get("task_reward"))
        due = self.due(info["env_steps"]) or (last and self.points[-1]["env_steps"] < self.offset + info["env_steps"])
        if due:  # kept before the evaluation too: a Ctrl-C inside it saves a checkpoint of this iteration
            self._write_kept(info)
            assert self.evaluate is not None, "Curve.evaluate: unset (the training stage binds one)"
            self.record(info["env_steps"], self.evaluate(policy), info["wall_s"])
        self._write_kept(info)

    def _write_kept(self, info: dict) -> None:
        if self._keep is not None:
            from .policy_io import write_json

            path, meta = self._keep
            write_json(path, {**meta, "stage_steps": int(info["env_steps"]), "points": self.points,
                              "rewards": self.rewards})

    # ------------------------------------------------------------------ a run killed and resumed
    def keep_in(self, path: str, meta: dict) -> None:
        """After every iteration write the points and rewards so far to ``path``, with ``meta`` (what the run is)
        and ``stage_steps`` (the stage's steps at that iteration): what :meth:`restore` continues from when a killed
        run is resumed from its last checkpoint. Written before that iteration's checkpoint, so the file always
        reaches at least as far as the checkpoint does."""
        self._keep = (path, dict(meta))

    def restore(self, saved: dict, stage_steps: int) -> None:
        """Continue the curve of a killed run (``saved``: what :meth:`keep_in` wrote) from its checkpoint at
        ``stage_steps`` steps of this stage: the points and rewards up to there; the next evaluation is the first
        one due after the last point kept (one the killed run did not finish is judged at the next iteration), and
        the rest are recorded again as the resumed run gets there."""
        upto = self.offset + int(stage_steps)
        if int(saved["stage_steps"]) < int(stage_steps):
            raise ValueError(f"Curve.restore: the saved curve reaches {saved['stage_steps']} steps, the checkpoint "
                             f"{stage_steps}: it cannot be continued")
        self.points = [p for p in saved["points"] if p["env_steps"] <= upto]
        self.rewards = [r for r in saved["rewards"] if r["env_steps"] <= upto]
        self.mark(self.points[-1]["env_steps"] - self.offset if self.points else 0)
