"""ProcessVecEnv: one env's worlds split over worker processes, one per CPU core, feeding one learner.

Warp runs each CPU kernel on one thread, so one process steps its worlds on one core. Here P worker processes
(spawned: Warp and Newton do not survive a fork) each build the env for their share of the worlds; actions,
observations, rewards and dones travel through shared-memory tensors, and a pipe per worker carries the step
command back and forth with the worker's scalar logs. Sub-env ``r`` draws its goals from seed
``seed + SEED_STRIDE * r`` (rank 0 keeps the env's own seed). CPU only.
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass, field

import torch
import torch.multiprocessing as mp
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from ..validate import ConfigError

SEED_STRIDE = 7919  # seeds of the sub-envs: distinct goal streams per process


def split_worlds(worlds: int, processes: int) -> list[tuple[int, int]]:
    """(first world, count) of each of ``processes`` workers: ``worlds`` split as evenly as possible, the first
    workers one larger where it does not divide."""
    sizes = [worlds // processes + (r < worlds % processes) for r in range(processes)]
    return [(sum(sizes[:r]), sizes[r]) for r in range(processes)]


@dataclass
class EnvFactory:
    """Picklable recipe of a training env: ``build_env(stage, spec, config, num_envs, "cpu", seed, local)`` in the
    worker, the frozen local policy loaded there from ``local_dir`` (or an untrained one of the local preset's
    size with ``random_local``, for benchmarks). With ``evaluation`` it is the evaluation env instead (the task
    without curricula) and every worker draws its slice of the one goal stream of ``seed``: the goals of one
    process's ``num_envs`` worlds, whatever the number of workers."""

    stage: str
    spec: dict
    config: dict
    seed: int
    local_dir: str | None = None
    random_local: bool = False
    evaluation: bool = False
    # a layer-1 run's live actor as the local policy (envs.stack_probe): its task (a ReachConfig as a dict); the
    # weights come with each set_local_actor
    live_reach: dict | None = None
    extra: dict = field(default_factory=dict)

    def __call__(self, num_envs: int, rank: int, first_world: int = 0):
        from ..policy_io import load_policy_dir
        from ..spec import SnakeSpec
        from .stages import build_env, random_local_policy

        spec = SnakeSpec.from_dict(self.spec)
        local = None
        if self.local_dir is not None:
            local = load_policy_dir(self.local_dir, "cpu")
        elif self.random_local:
            local = random_local_policy(spec, "cpu")
        elif self.live_reach is not None:
            from .config import ReachConfig
            from .local_policy import LiveLocal

            local = LiveLocal(ReachConfig.from_dict(self.live_reach))
        if not self.evaluation:
            return build_env(self.stage, spec, self.config, num_envs, "cpu", self.seed + SEED_STRIDE * rank, local)
        env = build_env(self.stage, spec, self.config, num_envs, "cpu", self.seed, local, held_out=True)
        env.first_world = first_world
        env.restart()  # the construction drew worlds 0.. of the stream; this slice's own goals from here on
        return env


def _worker(factory: EnvFactory, num_envs: int, rank: int, first_world: int, conn) -> None:
    from ..runtime import quiet_runtime

    quiet_runtime()
    try:
        env = factory(num_envs, rank, first_world)
        conn.send(("ready", {"obs_dim": env.get_observations()["policy"].shape[1], "num_actions": env.num_actions,
                             "max_episode_length": env.max_episode_length,
                             "control_steps_per_step": getattr(env, "control_steps_per_step", 1),
                             "solver_name": env.sim.solver_name, "spec": env.spec, "cfg": env.cfg}))
        bufs = conn.recv()  # shared tensors: this worker's rows of obs, reward, done, time_outs, actions, goals
        bufs["obs"].copy_(env.get_observations()["policy"])
        bufs["goal"].copy_(env.goal_in_mount())
        conn.send(("ok", None))
        while True:
            cmd = conn.recv()
            if cmd == "step":
                obs, rew, done, extras = env.step(bufs["actions"])
                bufs["obs"].copy_(obs["policy"])
                bufs["reward"].copy_(rew)
                bufs["done"].copy_(done)
                bufs["time_outs"].copy_(extras.get("time_outs", done))
                bufs["episode_length"].copy_(env.episode_length_buf)
                bufs["goal"].copy_(env.goal_in_mount())
                log = {k: float(v) for k, v in extras.get("log", {}).items()}
                ended = int(done.sum())
                # the ended episodes' final distances (evaluate.run_episodes reads them), in world order
                conn.send(("ok", (log, ended, env.last_final_dist.clone() if ended else None)))
            elif isinstance(cmd, tuple) and cmd[0] == "set_local_actor":
                env.local_policy = cmd[1]  # fold observations [rows, obs_dim] -> fold actions
                conn.send(("ok", None))
            elif cmd == "restart":
                bufs["obs"].copy_(env.restart()["policy"])
                bufs["goal"].copy_(env.goal_in_mount())
                conn.send(("ok", None))
            elif cmd == "close":
                conn.send(("ok", None))
                return
    except ConfigError as e:  # a bad setting: the parent raises it as it is, one line as in one process
        conn.send(("config_error", str(e)))
    except Exception:  # sent to the parent, which raises it with the worker's traceback
        conn.send(("error", traceback.format_exc()))


#: Log keys averaged over the episodes that ended (not over all worlds).
_PER_EPISODE_KEYS = ("/success_rate", "/final_distance")
#: Log keys that are counts: summed over the workers.
_SUMMED_KEYS = ("/diverged_worlds",)


class ProcessVecEnv(VecEnv):
    """The env ``factory`` builds, with ``num_envs`` worlds split over ``processes`` worker processes, as one
    rsl-rl VecEnv on the CPU. Observations are ``{"policy": [num_envs, obs_dim]}``; logs are world-weighted
    means of the workers' (episode-weighted for success rate and final distance). What evaluate.run_episodes
    reads of an env is here too (``restart``, ``goal_in_mount``, ``last_final_dist``, ``spec``, ``cfg``): with an
    evaluation factory it judges the same goals as one process's env of ``num_envs`` worlds."""

    def __init__(self, factory: EnvFactory, num_envs: int, processes: int):
        if processes < 2 or processes > num_envs:
            raise ConfigError(f"processes: got {processes}, allowed: 2..{num_envs} (the number of worlds)")
        self.num_envs, self.device = num_envs, torch.device("cpu")
        split = split_worlds(num_envs, processes)
        sizes = [count for _, count in split]
        self._bounds = [(first, first + count) for first, count in split]
        ctx = mp.get_context("spawn")
        self._conns, self._procs = [], []
        for r, n in enumerate(sizes):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(factory, n, r, self._bounds[r][0], child), daemon=True)
            p.start()
            self._conns.append(parent)
            self._procs.append(p)
        metas = [self._recv(r) for r in range(processes)]
        meta = metas[0]
        self.num_actions, self.max_episode_length = meta["num_actions"], meta["max_episode_length"]
        self.control_steps_per_step, self.solver_name = meta["control_steps_per_step"], meta["solver_name"]
        self.spec, self.cfg = meta["spec"], meta["cfg"]  # the snake and the task (a ReachConfig), as one env's
        self.last_final_dist = torch.zeros(0)
        W = num_envs
        self._obs = torch.zeros(W, meta["obs_dim"]).share_memory_()
        self._reward = torch.zeros(W).share_memory_()
        self._done = torch.zeros(W, dtype=torch.bool).share_memory_()
        self._time_outs = torch.zeros(W, dtype=torch.bool).share_memory_()
        self._actions = torch.zeros(W, self.num_actions).share_memory_()
        self.episode_length_buf = torch.zeros(W, dtype=torch.long).share_memory_()
        self._goal = torch.zeros(W, 3).share_memory_()
        for r, (lo, hi) in enumerate(self._bounds):
            self._conns[r].send({"obs": self._obs[lo:hi], "reward": self._reward[lo:hi], "done": self._done[lo:hi],
                                 "time_outs": self._time_outs[lo:hi], "actions": self._actions[lo:hi],
                                 "episode_length": self.episode_length_buf[lo:hi], "goal": self._goal[lo:hi]})
        for r in range(processes):
            self._recv(r)

    def _recv(self, rank: int):
        try:
            status, payload = self._conns[rank].recv()
        except EOFError:
            raise RuntimeError(f"ProcessVecEnv: worker {rank} died (exit code {self._procs[rank].exitcode})") from None
        if status == "config_error":
            self.close()
            raise ConfigError(payload)
        if status == "error":
            self.close()
            raise RuntimeError(f"ProcessVecEnv: worker {rank} failed:\n{payload}")
        return payload

    def get_observations(self) -> TensorDict:
        """Current observations ``{"policy": [num_envs, obs_dim]}`` (a copy)."""
        return TensorDict({"policy": self._obs.clone()}, batch_size=[self.num_envs])

    def goal_in_mount(self) -> torch.Tensor:
        """Global goals in the mount (fold 0's base) frame [num_envs, 3] (a copy)."""
        return self._goal.clone()

    def set_local_actor(self, actor) -> None:
        """Every worker's local policy (an EnvFactory with ``live_reach``) is ``actor`` from now on: a picklable
        module of fold observations [rows, obs_dim] -> fold actions, sent to each (envs.stack_probe sends rsl-rl's
        export copy of the live model)."""
        for c in self._conns:
            c.send(("set_local_actor", actor))
        for r in range(len(self._conns)):
            self._recv(r)

    def restart(self) -> TensorDict:
        """Every world back to episode 0 of its goal stream (the same goals as after construction)."""
        for c in self._conns:
            c.send("restart")
        for r in range(len(self._conns)):
            self._recv(r)
        return self.get_observations()

    def step(self, actions: torch.Tensor):
        """Step every worker's worlds with its rows of ``actions`` [num_envs, num_actions], all at once."""
        self._actions.copy_(actions.view(self.num_envs, -1))
        for c in self._conns:
            c.send("step")
        results = [self._recv(r) for r in range(len(self._conns))]
        ended = [d for _, nd, d in results if nd]
        if ended:
            self.last_final_dist = torch.cat(ended)
        sizes = [hi - lo for lo, hi in self._bounds]
        log: dict = {}
        for key in {k for lg, _, _ in results for k in lg}:
            if key in _SUMMED_KEYS:
                log[key] = torch.tensor(sum(lg.get(key, 0.0) for lg, _, _ in results))
                continue
            per_episode = key in _PER_EPISODE_KEYS
            pairs = [(lg[key], nd if per_episode else n) for (lg, nd, _), n in zip(results, sizes) if key in lg]
            weight = sum(w for _, w in pairs)
            if weight:
                log[key] = torch.tensor(sum(v * w for v, w in pairs) / weight)
        extras = {"time_outs": self._time_outs.clone(), "log": log}
        return self.get_observations(), self._reward.clone(), self._done.clone(), extras

    def close(self) -> None:
        """Stop the workers."""
        for c, p in zip(self._conns, self._procs):
            if p.is_alive():
                try:
                    c.send("close")
                    c.recv()
                except (OSError, EOFError, BrokenPipeError):
                    pass
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass
