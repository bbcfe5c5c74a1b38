"""torchrun-style data-parallel PPO on the CPU (gloo): two ranks with different worlds end with one policy."""

import os
import socket

import torch
from torch.multiprocessing.spawn import start_processes


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank_main(rank: int, port: int, out: str) -> None:
    os.environ.update(WORLD_SIZE="2", RANK=str(rank), LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    torch.set_num_threads(1)
    from modsnake_warp import SnakeSpec
    from modsnake_warp.envs import FlatEnv
    from modsnake_warp.train.driver import RANK_SEED_STRIDE, train_stage
    from modsnake_warp.train.flat import PRESET
    from modsnake_warp.train.ppo import PPOTrainer

    torch.manual_seed(rank)  # different initial weights per rank: the broadcast must make them one
    env = FlatEnv(SnakeSpec(), num_envs=4, seed=RANK_SEED_STRIDE * rank)
    trainer = PPOTrainer(env, {**PRESET["runner"], "num_steps_per_env": 8}, log_dir=None)
    init = {k: v.clone() for k, v in trainer.alg.actor.state_dict().items()}
    trainer.learn(3)
    torch.save({"init": init, "final": trainer.alg.actor.state_dict(), "obs": env.get_observations()["policy"],
                "steps": trainer.state.env_steps}, os.path.join(out, f"rank{rank}.pt"))
    # The training stage on two ranks: rank 0 alone writes; steps count both ranks' worlds.
    m = train_stage("flat", os.path.join(out, "stage"), overrides={"num_envs": 4, "iterations": 2, "eval_every": 0,
                                                                   "eval_episodes": 4}, quiet=True)
    torch.save(m, os.path.join(out, f"stage_rank{rank}.pt"))


def test_two_gloo_ranks_end_with_identical_policies(tmp_path):
    out = str(tmp_path)
    start_processes(_rank_main, args=(_free_port(), out), nprocs=2, start_method="spawn")
    r0, r1 = (torch.load(os.path.join(out, f"rank{r}.pt")) for r in (0, 1))
    assert not torch.equal(r0["obs"], r1["obs"]), "the ranks must step different worlds"
    assert any(not torch.equal(r0["init"][k], r1["init"][k]) for k in r0["init"]), "seeded differently"
    for k in r0["final"]:  # weights and the observation normalizer's statistics
        assert torch.equal(r0["final"][k], r1["final"][k]), k
    assert any(not torch.equal(r0["final"][k], r0["init"][k]) for k in r0["init"]), "training changed nothing"
    assert r0["steps"] == 3 * 2 * 4 * 8  # both ranks' worlds
    m0, m1 = (torch.load(os.path.join(out, f"stage_rank{r}.pt")) for r in (0, 1))
    assert m0["world_size"] == 2 and m0["env_steps"] == 2 * 2 * 4 * 24 and "success_rate" in m0
    assert m1 == {"stage": "flat", "rank": 1, "world_size": 2, "env_steps": 2 * 2 * 4 * 24, "iterations": 2}
    assert os.path.isfile(os.path.join(out, "stage", "policy.pt"))
