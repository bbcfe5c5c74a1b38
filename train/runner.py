"""The rsl-rl 5.5.1 OnPolicyRunner configuration the PPO presets share; each preset states only what differs."""

from __future__ import annotations

#: PPO settings of every preset unless it says otherwise.
PPO_ALGORITHM = {
    "class_name": "PPO",
    "learning_rate": 1.0e-3,
    "schedule": "adaptive",
    "desired_kl": 0.01,
    "entropy_coef": 0.01,
    "num_learning_epochs": 5,
    "num_mini_batches": 4,
    "gamma": 0.99,
    "lam": 0.95,
    "clip_param": 0.2,
    "value_loss_coef": 1.0,
    "max_grad_norm": 1.0,
    # rsl-rl's own: the update's forward passes and losses under torch.autocast to bfloat16 (weights, Adam and the
    # rollouts stay float32); fast only where the device computes bfloat16 natively (a GPU; a CPU with AVX512-BF16
    # or AMX). "auto": bfloat16 where train.presets.native_bfloat16 says so, resolved when a run starts
    "use_mixed_precision": False,
}


def ppo_runner(*, num_steps_per_env: int, hidden_dims: list[int], init_std: float,
               zero_init_actor_output: bool = False, actor_lr_scale: float = 1.0, critic_warmup: int = 0,
               save_interval: int = 50, **algorithm) -> dict:
    """An OnPolicyRunner dict: MLP actor and critic of ``hidden_dims`` (ELU, observation normalization), a
    Gaussian actor of scalar ``init_std``, PPO with :data:`PPO_ALGORITHM` updated by ``algorithm``.
    Ours, not rsl-rl's: ``zero_init_actor_output`` starts the actor at a zero mean action; ``actor_lr_scale``
    gives the actor (its std included) that fraction of the learning rate, the critic the whole; ``critic_warmup``
    trains only the critic for that many first iterations (both need the fixed schedule)."""
    unknown = sorted(set(algorithm) - set(PPO_ALGORITHM))
    if unknown:  # a typo in a preset file, caught when it is imported
        raise KeyError(f"ppo_runner: unknown algorithm key(s) {unknown}, allowed: {sorted(PPO_ALGORITHM)}")
    runner: dict = {"num_steps_per_env": num_steps_per_env}
    if zero_init_actor_output:
        runner["zero_init_actor_output"] = True
    runner.update(actor_lr_scale=actor_lr_scale, critic_warmup=critic_warmup)
    runner.update({
        "save_interval": save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(hidden_dims),
            "activation": "elu",
            "obs_normalization": True,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": init_std, "std_type": "scalar"},
        },
        "critic": {"class_name": "MLPModel", "hidden_dims": list(hidden_dims), "activation": "elu",
                   "obs_normalization": True},
        "algorithm": {**PPO_ALGORITHM, **algorithm},
    })
    return runner
