"""Tiny arena, policies and hand-made rewards for the gradient-trainer tests."""

from types import SimpleNamespace

import torch

from ppgail.models.policy import ModularPolicy
from ppgail.sim.arena import Arena
from ppgail.train.gradcommon import decide

MAX_TURN = 0.25


def tiny_arena(boundary="reflect", n_prey=4):
    return Arena(50, 50, n_prey, 1, 5, 5, 0.5, MAX_TURN, 5, boundary=boundary)


def tiny_policies(seed=0, noise="per_neighbour"):
    torch.manual_seed(seed)  # test code: module init only
    return {"predator": ModularPolicy(4, (16, 8, 4), noise=noise),
            "prey": ModularPolicy(5, (16, 8, 4), noise=noise)}


def turn_left_reward(win):
    """Hand-made reward 'turn left': minus the mean change of every neighbour's bearing in
    the focal frame (a left turn by d rotates every bearing by -d), per max_turn. Smooth
    in the features, so BPTT can differentiate it."""
    out = {}
    for r, w in win.items():
        o = 1 if r == "prey" else 0
        b = torch.atan2(w.x[..., o + 1], w.x[..., o] + 1e-9)
        db = torch.remainder(b[:, 1:] - b[:, :-1] + torch.pi, 2 * torch.pi) - torch.pi
        m = (w.mask[:, 1:] & w.mask[:, :-1]).to(db.dtype)
        reward = -(db * m).sum(-1) / m.sum(-1).clamp_min(1.0) / MAX_TURN
        out[r] = (reward, w.agent_mask[:, 1:] & w.agent_mask[:, :-1])
    return out


def init_fn(arena):
    return lambda n, g: arena.random_state((n,), 20.0, g)


def mean_action(arena, policies, seed=123, worlds=64, steps=8):
    """Mean deterministic action of every agent over a fixed rollout (1 = always left)."""
    g = torch.Generator().manual_seed(seed)
    s = arena.random_state((worlds,), 20.0, g)
    total = 0.0
    with torch.no_grad():
        for _ in range(steps):
            a, _ = decide(arena, arena.observe(s), policies, deterministic=True)
            total += float(a.mean())
            s = arena.step(s, a)
    return total / steps


def flat_params(policies):
    return torch.cat([torch.nn.utils.parameters_to_vector(p.parameters()) for p in policies.values()])


def constant_expert(arena, action):
    """A stand-in expert dataset: 16 one-frame windows whose every action is ``action``."""
    s = arena.random_state((16,), 20.0, torch.Generator().manual_seed(3))
    roles = {}
    for r, f in arena.observe(s).items():
        x = torch.cat([f.x, torch.full_like(f.x[..., :1], action)], -1)
        roles[r] = SimpleNamespace(x=x[:, None], mask=f.mask[:, None], agent_mask=f.agent_mask[:, None])
    return SimpleNamespace(roles=roles, sample=lambda split, n, gen: torch.randint(16, (n,), generator=gen))
