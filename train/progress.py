"""Progress lines of a training run (the console side of it; TensorBoard is rsl-rl's logger)."""

from __future__ import annotations


def fmt_time(s: float) -> str:
    """Seconds as ``42s`` or ``3m05s``."""
    s = int(round(s))
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


def fmt_steps(n: int) -> str:
    """Env steps as ``20k`` or ``1.84M``."""
    return f"{n / 1e6:.2f}M" if n >= 1e6 else f"{n / 1e3:.0f}k"


class Progress:
    """Prints ``[TAG] ...`` lines, flushed, unless ``quiet``. For a PPO run, :meth:`iteration` prints the first
    iteration, every 10th and every validated one, with steps, training and validation success, reward,
    throughput and ETA."""

    def __init__(self, tag: str, quiet: bool = False):
        self.tag = f"[{tag}]"
        self.quiet = quiet
        self.start_it = self.end_it = 0
        self.wall0 = 0.0
        self._train_success = None  # the last iteration's that had finished episodes

    def say(self, text: str) -> None:
        """One line."""
        if not self.quiet:
            print(f"{self.tag} {text}", flush=True)

    def begin(self, start_it: int, end_it: int, wall0: float) -> None:
        """Iterations ``start_it + 1 .. end_it`` follow, from ``wall0`` seconds of training (a resume's)."""
        self.start_it, self.end_it, self.wall0 = start_it, end_it, wall0

    def iteration(self, info: dict, validation: float | None = None, *, stack: float | None = None,
                  stack_folds: int = 0) -> None:
        """After a PPO iteration: ``info`` from :meth:`~modsnake_warp.train.ppo.PPOTrainer.learn`,
        ``validation`` the validation success if it was judged this iteration, ``stack`` the θ = 0 stack's of
        ``stack_folds`` folds beside it (layer 1's ``stack_validation``)."""
        it = info["iteration"]
        if info["train_success"] is not None:
            self._train_success = info["train_success"]
        done = it - self.start_it
        rate = info["env_steps"] / max(info["wall_s"], 1e-9)
        eta = (info["wall_s"] - self.wall0) / done * (self.end_it - it)
        train = "  n/a " if self._train_success is None else f"{100 * self._train_success:5.1f}%"
        held = "" if validation is None else f"  validation {100 * validation:5.1f}%"
        if held and stack is not None:
            held += f" ({stack_folds} folds at θ = 0: {100 * stack:.1f}%)"
        if held or done == 1 or it % 10 == 0:
            self.say(f"it {it:4d}/{self.end_it}  steps {fmt_steps(info['env_steps']):>6}  train-success {train}"
                     f"{held}  reward {info['mean_reward']:+.3f}  {rate / 1e3:.1f}k steps/s  ETA {fmt_time(eta)}")
