import torch
from omegaconf import OmegaConf

from ppgail.train.rewards import mean_score, role_reward, shaping


def test_mean_score_respects_validity():
    s = torch.tensor([[1.0, 3.0, 100.0], [2.0, 2.0, 2.0]])
    v = torch.tensor([[True, True, False], [True, True, True]])
    torch.testing.assert_close(mean_score(s, v), torch.tensor([2.0, 2.0]))


def test_shaped_reward_adds_avoid_and_attack():
    # P=1, steps=1, agents: predator at 0, prey at 3 and 4 on the x axis
    pos = torch.tensor([[[[0.0, 0.0], [3.0, 0.0], [4.0, 0.0]]]])
    scores = torch.zeros(1, 2)
    cfg = OmegaConf.create({"mode": "shaped", "lambda_avoid": 2.0, "lambda_attack": 10.0})
    prey = role_reward(cfg, "prey", scores, None, pos, None, n_predators=1, dist_scale=10.0)
    pred = role_reward(cfg, "predator", scores, None, pos, None, n_predators=1, dist_scale=10.0)
    torch.testing.assert_close(prey, torch.tensor([2.0 * 3.5 / 10]))
    torch.testing.assert_close(pred, torch.tensor([-10.0 * 3.0 / 10]))
    assert shaping("prey", pos, None, 1.0).item() == 3.5
    mean = OmegaConf.create({"mode": "mean", "lambda_avoid": 2.0, "lambda_attack": 1.0})
    torch.testing.assert_close(role_reward(mean, "prey", scores + 1, None, pos, None, 1, 10.0), torch.tensor([1.0]))
