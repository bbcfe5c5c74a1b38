"""run_episodes' success figures on a scripted env whose final distances are known: the task's 2 cm rate and the
reach-relative one (the threshold per 1.2 m of arm), against values worked out by hand."""

import pytest
import torch

from modsnake_warp.evaluate import run_episodes
from modsnake_warp.spec import SnakeSpec


class _Scripted:
    """An env of ``len(final)`` worlds whose one episode of 3 steps ends at the given final distances [m]."""

    max_episode_length = 3

    def __init__(self, spec: SnakeSpec, final):
        self.spec, self.num_envs = spec, len(final)
        self.cfg = type("Cfg", (), {"success_threshold": 0.02})()
        self._final, self._t = torch.tensor(final, dtype=torch.float32), 0
        self.last_final_dist = self._final

    def restart(self):
        self._t = 0
        return {}

    def goal_in_mount(self):
        return torch.full((self.num_envs, 3), 0.5)

    def step(self, _actions):
        self._t += 1
        done = torch.full((self.num_envs,), self._t == self.max_episode_length)
        return {}, None, done, {}


@pytest.mark.parametrize("folds, relative_m, relative_rate", [(2, 0.02, 0.25), (4, 0.04, 0.5), (8, 0.08, 0.75),
                                                              (1, 0.01, 0.25)])
def test_reach_relative_rate_scales_the_threshold_with_the_arm(folds, relative_m, relative_rate):
    # 0.6 m per fold of 6 links of 0.1 m: the 2 cm threshold is set for 1.2 m, so 1 / 2 / 4 / 8 folds give 1 / 2 / 4
    # / 8 cm. Final distances: one inside every threshold, then one inside 4 and 8 cm, one inside 8 cm, one outside.
    env = _Scripted(SnakeSpec(n=folds, k=6, link_length=0.1), [0.005, 0.03, 0.07, 0.12])
    res = run_episodes(env, lambda obs: torch.zeros(env.num_envs, 1))
    assert res["success_rate"] == pytest.approx(0.25)  # the task's rate never grows with the arm
    assert res["reach_relative_threshold_m"] == pytest.approx(relative_m)
    assert res["success_rate_reach_relative"] == pytest.approx(relative_rate)
