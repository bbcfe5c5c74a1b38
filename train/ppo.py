"""A thin PPO loop over rsl-rl's OnPolicyRunner: the same update, plus progress lines, held-out evaluation
hooks, step/time accounting and checkpoints that carry them (so a run can resume)."""

from __future__ import annotations

import atexit
import contextlib
import io
import os
import time
from dataclasses import dataclass, field

import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils import check_nan

from modsnake_warp.validate import ConfigError

#: Reward terms every reach env logs for its task (last tip to goal): their sum is the reward trend the methods
#: are compared by. The action-rate term is left out: it penalises theta for reuse and joint targets for flat.
TASK_REWARD_KEYS = ("/reward/distance", "/reward/proximity", "/reward/progress")


@dataclass
class TrainState:
    """What a run has done so far (saved in every checkpoint's ``infos``)."""

    iteration: int = 0  # PPO iterations done
    env_steps: int = 0  # environment control steps collected (all worlds)
    wall_s: float = 0.0  # training wall time (collection + update), over every session of the run [s]
    history: list = field(default_factory=list)  # held-out evaluations: dicts with env_steps, wall_s, success_rate
    total_wall_s: float = 0.0  # wall time of the run's processes up to the last save, all sessions [s]


def dist_ranks() -> tuple[int, int, int]:
    """(global rank, local rank, world size) of this process under torchrun (0, 0, 1 without it)."""
    return int(os.getenv("RANK", "0")), int(os.getenv("LOCAL_RANK", "0")), int(os.getenv("WORLD_SIZE", "1"))


def close_process_group() -> None:
    """Shut down the torch.distributed process group of a torchrun run, where one was started (registered at exit by
    the runner that starts it): a rank that exits with gloo's threads still running can abort ('terminate called
    without an active exception'; seen once in CI, on a rank that had written all its results). A no-op without one."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()


class _Runner(OnPolicyRunner):
    """rsl-rl's runner with a torch.distributed setup that also runs on the CPU: rsl-rl 5.5.1 hard-codes the nccl
    backend and cuda:LOCAL_RANK; here CUDA ranks use nccl on their own GPU and CPU ranks use gloo."""

    def _configure_multi_gpu(self) -> None:
        self.gpu_global_rank, self.gpu_local_rank, self.gpu_world_size = dist_ranks()
        self.is_distributed = self.gpu_world_size > 1
        if not self.is_distributed:
            self.cfg["multi_gpu"] = None
            return
        if not 0 <= self.gpu_global_rank < self.gpu_world_size:
            raise ConfigError(f"RANK: got {self.gpu_global_rank}, allowed: 0..{self.gpu_world_size - 1} (WORLD_SIZE)")
        self.cfg["multi_gpu"] = {"global_rank": self.gpu_global_rank, "local_rank": self.gpu_local_rank,
                                 "world_size": self.gpu_world_size}
        cuda = str(self.device).startswith("cuda")
        if cuda and str(self.device) != f"cuda:{self.gpu_local_rank}":
            raise ConfigError(f"--device: got {self.device} on local rank {self.gpu_local_rank}, allowed: "
                              f"cuda:{self.gpu_local_rank} (one GPU per rank)")
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(backend="nccl" if cuda else "gloo", rank=self.gpu_global_rank,
                                                 world_size=self.gpu_world_size)
            atexit.register(close_process_group)  # ours: closed at exit, whoever runs the training (CLI or library)
        if cuda:
            torch.cuda.set_device(self.gpu_local_rank)


class PPOTrainer:
    """rsl-rl PPO on ``env`` with ``runner_cfg`` (rsl-rl 5.5.1 dict). TensorBoard goes to ``log_dir`` if given.

    ``update_threads``: torch threads during the PPO update alone (collection keeps one). The env is idle while
    the update runs (one process steps its worlds, or ProcessVecEnv's workers wait for the next action), so on
    a CPU the update can take several cores (train.presets.update_threads). Where other runs share the cores
    (compare --jobs, torchrun ranks, two trainings at once) spinning OpenMP threads contend (measured: 2x slower
    per update); with OMP_WAIT_POLICY=PASSIVE, which `import modsnake_warp` sets, they do not."""

    def __init__(self, env, runner_cfg: dict, log_dir: str | None = None, device: str = "cpu",
                 update_threads: int = 1):
        self.env = env
        self.update_threads = update_threads
        cfg = {**runner_cfg, "algorithm": dict(runner_cfg["algorithm"])}
        from .presets import resolve_mixed_precision

        resolve_mixed_precision(cfg["algorithm"], str(device))  # "auto" in a preset the driver did not resolve (benches)
        # Ours, not rsl-rl's: start the actor at a zero mean action (the prior of a residual-style action).
        zero_init = bool(cfg.pop("zero_init_actor_output", False))
        self.actor_lr_scale = float(cfg.pop("actor_lr_scale", 1.0))
        self.critic_warmup = int(cfg.pop("critic_warmup", 0))
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # rsl-rl prints both models; our summary is shorter
                self.runner = _Runner(env, cfg, log_dir=log_dir, device=str(device))
        except (TypeError, ValueError, KeyError, AttributeError, ImportError) as e:
            raise ConfigError(f"preset.runner: rsl-rl rejected the configuration: {type(e).__name__}: {e}") from None
        self.alg = self.runner.alg
        if zero_init:
            last = [m for m in self.alg.actor.mlp.modules() if isinstance(m, torch.nn.Linear)][-1]
            with torch.no_grad():
                last.weight.zero_()
                last.bias.zero_()
        if self.actor_lr_scale != 1.0 or self.critic_warmup:
            # Two parameter groups, actor first: the actor's Adam step (about the learning rate per weight, whatever
            # the gradient's size) is large against a small init_std, while the critic needs the whole rate.
            lr = self.alg.learning_rate
            self.alg.optimizer = type(self.alg.optimizer)([
                {"params": list(self.alg.actor.parameters()), "lr": lr * self.actor_lr_scale},
                {"params": list(self.alg.critic.parameters()), "lr": lr}], lr=lr)
        self.state = TrainState()
        # Counted in simulator control steps, so envs that act every few control steps compare fairly.
        # Under torchrun every rank steps its own worlds: the iteration's steps are all ranks' steps.
        self.steps_per_iteration = (env.num_envs * cfg["num_steps_per_env"] * getattr(env, "control_steps_per_step", 1)
                                    * self.runner.gpu_world_size)

    # ------------------------------------------------------------------ checkpoints
    #: When this session started (the driver sets it to its own start, env building included) [s since epoch].
    session_start: float = 0.0
    _total_before: float = 0.0  # total_wall_s of the sessions before this one (from the resumed checkpoint) [s]

    def total_wall_s(self) -> float:
        """Wall time of the whole run so far: earlier sessions plus this one [s]."""
        return self._total_before + (time.time() - (self.session_start or time.time()))

    def save(self, path: str) -> None:
        """Write an rsl-rl checkpoint (models, optimizer, normalizers) with this run's :class:`TrainState`."""
        self.runner.current_learning_iteration = self.state.iteration
        self.state.total_wall_s = round(self.total_wall_s(), 2)
        tmp = f"{path}.tmp"
        self.runner.save(tmp, infos={"train_state": vars(self.state)})
        os.replace(tmp, path)

    def load(self, path: str) -> None:
        """Resume from a checkpoint written by :meth:`save`; a missing or corrupt file raises ConfigError."""
        if not os.path.isfile(path):
            raise ConfigError(f"checkpoint: {path} does not exist, allowed: a model.pt written by 'modsnake train'")
        try:
            infos = self.runner.load(path, map_location=str(self.env.device))
        except Exception as e:  # torch/rsl-rl raise many types for a bad file
            raise ConfigError(f"checkpoint: {path} could not be loaded ({type(e).__name__}: {e})") from None
        saved = (infos or {}).get("train_state")
        if saved is None:
            raise ConfigError(f"checkpoint: {path} has no train_state, allowed: a model.pt written by 'modsnake train'")
        self.state = TrainState(**saved)
        # A checkpoint from before total_wall_s existed has only the training time: the run took at least that.
        self._total_before = max(self.state.total_wall_s, self.state.wall_s)

    def load_weights(self, path: str) -> int:
        """Load a checkpoint's models (as :meth:`load`) but keep this run's :class:`TrainState`; returns the
        iteration the checkpoint was saved at (what an exported policy of it must be labelled with)."""
        state, total = self.state, self._total_before
        self.load(path)
        saved_at = self.state.iteration
        self.state, self._total_before = state, total
        return saved_at

    def policy(self):
        """The current deterministic actor (an rsl-rl MLPModel taking the observation TensorDict)."""
        return self.alg.get_policy()

    # ------------------------------------------------------------------ training
    def _update(self):
        """alg.update() with :attr:`update_threads` torch threads, one again afterwards; during the critic's
        warm-up the actor's learning rate is 0."""
        if self.critic_warmup:
            warm = self.state.iteration < self.critic_warmup
            self.alg.optimizer.param_groups[0]["lr"] = 0.0 if warm else self.alg.learning_rate * self.actor_lr_scale
        if self.update_threads <= 1:
            return self.alg.update()
        before = torch.get_num_threads()
        torch.set_num_threads(self.update_threads)
        try:
            return self.alg.update()
        finally:
            torch.set_num_threads(before)

    def learn(self, iterations: int, on_iteration=None) -> TrainState:
        """Run ``iterations`` PPO iterations. ``on_iteration(trainer, info)`` is called after each one with
        ``info = {"iteration", "env_steps", "wall_s", "train_success", "mean_reward", "task_reward", "collect_s",
        "learn_s"}`` (``task_reward``: the mean per-step sum of the task's reward terms, see TASK_REWARD_KEYS)."""
        runner, alg, env = self.runner, self.alg, self.env
        obs = env.get_observations().to(runner.device)
        alg.train_mode()
        if runner.is_distributed:
            alg.broadcast_parameters()  # every rank starts from rank 0's weights (and after a resume, too)
        # rsl-rl stores the git diff beside TensorBoard (kept: it records the code of the run) and prints a line
        # saying so; only --verbose shows it.
        from modsnake_warp.runtime import verbose

        with contextlib.nullcontext() if verbose() else contextlib.redirect_stdout(io.StringIO()):
            runner.logger.init_logging_writer()
        check = runner.cfg.get("check_for_nan", True)
        for _ in range(iterations):
            t0 = time.time()
            successes, rewards, task_rewards = [], [], []
            with torch.inference_mode():
                for _ in range(runner.cfg["num_steps_per_env"]):
                    actions = alg.act(obs)
                    obs, rew, dones, extras = env.step(actions.to(env.device))
                    if check:  # as rsl-rl's own loop: a NaN the env did not catch must stop the run, not train
                        check_nan(obs, rew, dones)
                    obs, rew, dones = obs.to(runner.device), rew.to(runner.device), dones.to(runner.device)
                    alg.process_env_step(obs, rew, dones, extras)
                    runner.logger.process_env_step(rew, dones, extras, None)
                    rewards.append(rew.mean())
                    task = [v for key, v in extras["log"].items() if key in TASK_REWARD_KEYS]
                    if task:
                        task_rewards.append(torch.stack([torch.as_tensor(v, dtype=torch.float32) for v in task]).sum())
                    if "/success_rate" in extras["log"]:
                        successes.append(float(extras["log"]["/success_rate"]))
                t1 = time.time()
                alg.compute_returns(obs)
            loss = self._update()
            t2 = time.time()
            st = self.state
            with contextlib.redirect_stdout(io.StringIO()):  # keep TensorBoard, drop rsl-rl's console block
                runner.logger.log(
                    it=st.iteration, start_it=0, total_it=st.iteration + 1, collect_time=t1 - t0, learn_time=t2 - t1,
                    loss_dict=loss, learning_rate=alg.learning_rate, action_std=alg.get_policy().output_std,
                    rnd_weight=None,
                )
            st.iteration += 1
            st.env_steps += self.steps_per_iteration
            st.wall_s += t2 - t0
            if on_iteration is not None:
                on_iteration(self, {
                    "iteration": st.iteration, "env_steps": st.env_steps, "wall_s": st.wall_s,
                    "train_success": sum(successes) / len(successes) if successes else None,
                    "mean_reward": float(torch.stack(rewards).mean()), "collect_s": t1 - t0, "learn_s": t2 - t1,
                    "task_reward": float(torch.stack(task_rewards).mean()) if task_rewards else None,
                })
        runner.logger.stop_logging_writer() if runner.logger.writer is not None else None
        return self.state
