"""The batched arena (thesis §4.4): kinematics, walls, batching, observations, validation."""

import math

import pytest
import torch

from ppgail.config import compose
from ppgail.data.features import arena_dist_scale, scene_features
from ppgail.sim.arena import Arena, ArenaState, rollout


def make_arena(**kw):
    args = dict(width=50.0, height=40.0, n_prey=3, n_predators=1, prey_speed=5.0, pred_speed=7.0,
                step_size=0.5, max_turn=0.25, max_speed=7.0)
    args.update(kw)
    return Arena(**args)


def state(pos, heading, present=None):
    return ArenaState.from_positions(torch.tensor(pos), torch.tensor(heading),
                                     None if present is None else torch.tensor(present))


def test_straight_and_turning_steps_follow_the_convention():
    ar = make_arena()
    s = state([[10.0, 10.0], [20.0, 20.0], [30.0, 20.0], [25.0, 5.0]], [0.0, 1.0, -2.0, math.pi / 2])
    a = torch.tensor([0.5, 1.0, 0.0, 2.0])  # straight, +max, -max, clipped to +max
    n = ar.step(s, a)
    expect_h = torch.tensor([0.0, 1.25, -2.25, math.pi / 2 + 0.25])
    assert torch.allclose(n.heading, expect_h, atol=1e-6)
    speed = torch.tensor([7.0, 5.0, 5.0, 5.0])  # agent 0 is the predator
    step = (speed * 0.5)[:, None] * torch.stack([expect_h.cos(), expect_h.sin()], -1)
    assert torch.allclose(n.pos, s.pos + step, atol=1e-5)
    v = ar.velocity(n)
    assert torch.allclose(v.norm(dim=-1), speed, atol=1e-5)


def test_walls_clamp_position_and_reflect_heading():
    ar = make_arena()
    # agent 1 leaves through the right wall (x > 50), agent 2 through the top (y > 40),
    # agent 3 through the corner (both)
    s = state([[10.0, 10.0], [49.0, 20.0], [20.0, 39.5], [49.5, 39.5]],
              [0.0, 0.3, math.pi / 2 - 0.2, math.pi / 4])
    n = ar.step(s, torch.full((4,), 0.5))
    assert n.pos[1, 0].item() == 50.0 and 0 < n.pos[1, 1].item() < 40
    assert n.heading[1].item() == pytest.approx(math.pi - 0.3, abs=1e-6)
    assert n.pos[2, 1].item() == 40.0
    assert n.heading[2].item() == pytest.approx(-(math.pi / 2 - 0.2), abs=1e-6)
    assert n.pos[3].tolist() == [50.0, 40.0]
    assert n.heading[3].item() == pytest.approx(-3 * math.pi / 4, abs=1e-6)
    # after reflection the agents move back inside
    n2 = ar.step(n, torch.full((4,), 0.5))
    assert (n2.pos[1:, 0] < 50).all() and (n2.pos[2:, 1] < 40).all()
    # a long random walk never leaves the arena
    g = torch.Generator().manual_seed(1)
    ro = rollout(ar, ar.random_state((8,), side=30.0, generator=g),
                 lambda st, obs: torch.rand(st.heading.shape, generator=g), 200)
    assert ro.pos[..., 0].min() >= 0 and ro.pos[..., 0].max() <= 50
    assert ro.pos[..., 1].min() >= 0 and ro.pos[..., 1].max() <= 40


def test_periodic_and_none_boundaries():
    per = make_arena(boundary="periodic")
    s = state([[49.0, 1.0], [1.0, 39.5], [20.0, 20.0], [20.0, 20.0]], [0.0, math.pi / 2, 0.0, 0.0])
    n = per.step(s, torch.full((4,), 0.5))
    assert n.pos[0, 0].item() == pytest.approx(49.0 + 3.5 - 50.0, abs=1e-5)
    assert n.pos[1, 1].item() == pytest.approx(39.5 + 2.5 - 40.0, abs=1e-5)
    assert n.heading[0].item() == 0.0
    free = make_arena(boundary="none")
    n = free.step(s, torch.full((4,), 0.5))
    assert n.pos[0, 0].item() == pytest.approx(52.5, abs=1e-5)


def test_any_leading_batch_dims_match_the_flat_computation():
    ar = make_arena()
    g = torch.Generator().manual_seed(0)
    s = ar.random_state((3, 5), side=20.0, generator=g)  # population x worlds
    a = torch.rand(3, 5, 4, generator=g)
    n = ar.step(s, a)
    assert n.pos.shape == (3, 5, 4, 2) and n.heading.shape == (3, 5, 4)
    flat = ar.step(ArenaState(s.pos.reshape(15, 4, 2), s.heading.reshape(15, 4),
                              s.present.reshape(15, 4)), a.reshape(15, 4))
    assert torch.equal(flat.pos.reshape(3, 5, 4, 2), n.pos)
    obs = ar.observe(n)
    assert obs["predator"].x.shape == (3, 5, 1, 3, 4)
    assert obs["prey"].x.shape == (3, 5, 3, 3, 5)
    with pytest.raises(ValueError, match="action must have shape"):
        ar.step(s, torch.rand(3, 5, 3))


def test_observe_is_scene_features_bit_for_bit():
    ar = make_arena()
    g = torch.Generator().manual_seed(3)
    s = ar.random_state((2, 4), side=25.0, generator=g)
    s.present[1, 2, 3] = False
    obs = ar.observe(s)
    speed = torch.tensor([7.0, 5.0, 5.0, 5.0])
    vel = speed[:, None] * torch.stack([s.heading.cos(), s.heading.sin()], -1)
    ref = scene_features(s.pos, vel, s.heading, s.present, 1,
                         dist_scale=arena_dist_scale(50.0, 40.0), max_speed=7.0)
    assert obs.keys() == ref.keys()
    for role in ref:
        assert torch.equal(obs[role].x, ref[role].x)
        assert torch.equal(obs[role].mask, ref[role].mask)
        assert torch.equal(obs[role].agent_mask, ref[role].agent_mask)
    assert not obs["prey"].agent_mask[1, 2, 2]


def test_absent_agents_are_frozen():
    ar = make_arena()
    s = state([[10.0, 10.0], [20.0, 20.0], [30.0, 20.0], [25.0, 5.0]], [0.0, 1.0, -2.0, 0.5],
              [True, True, False, True])
    n = ar.step(s, torch.ones(4))
    assert torch.equal(n.pos[2], s.pos[2]) and n.heading[2] == s.heading[2]
    assert not torch.equal(n.pos[1], s.pos[1])


def test_rollout_shapes_and_determinism():
    ar = make_arena(n_predators=0, n_prey=5)

    def go(seed):
        g = torch.Generator().manual_seed(seed)
        s0 = ar.random_state((2,), side=10.0, generator=g)
        return rollout(ar, s0, lambda st, obs: torch.rand(st.heading.shape, generator=g), 6)

    r1, r2, r3 = go(0), go(0), go(1)
    assert r1.pos.shape == (2, 7, 5, 2) and r1.heading.shape == (2, 7, 5)
    assert r1.present.shape == (2, 7, 5) and r1.action.shape == (2, 6, 5)
    assert torch.equal(r1.pos, r2.pos) and torch.equal(r1.heading, r2.heading)
    assert not torch.equal(r1.pos, r3.pos)
    # the recorded turn is what the step applied (no walls hit this close to the centre)
    from ppgail.data.features import wrap_angle
    assert torch.allclose(wrap_angle(r1.heading[:, 1:] - r1.heading[:, :-1]), r1.turn, atol=1e-5)
    # the policy sees the arena's observation
    seen = []
    rollout(ar, ar.random_state((2,), side=10.0), lambda st, obs: seen.append(obs) or
            torch.full(st.heading.shape, 0.5), 2)
    assert len(seen) == 2 and seen[0]["prey"].x.shape == (2, 5, 4, 4)


def test_from_cfg_and_clear_errors_naming_the_field():
    cfg = compose(["expert=couzin_predator_prey", "tracker=none"])
    ar = Arena.from_cfg(cfg.env, n_prey=32, n_predators=1)
    assert (ar.width, ar.height, ar.prey_speed, ar.step_size, ar.max_turn) == (50, 50, 5, 0.5, 0.25)
    assert ar.n_agents == 33 and ar.speed.shape == (33,)
    for field, value in [("width", -50.0), ("height", 0.0), ("prey_speed", 0.0),
                         ("pred_speed", -1.0), ("step_size", 0.0), ("max_turn", 0.0),
                         ("max_turn", -0.1), ("max_speed", 0.0)]:
        bad = cfg.env.copy()
        bad[field] = value
        with pytest.raises(ValueError, match=rf"env\.{field} must be a finite number > 0"):
            Arena.from_cfg(bad, n_prey=3, n_predators=1)
    with pytest.raises(ValueError, match="boundary must be one of"):
        make_arena(boundary="bouncy")
    with pytest.raises(ValueError, match="n_predators must be 0 or 1"):
        make_arena(n_predators=2)
    with pytest.raises(ValueError, match="n_prey must be >= 2"):
        make_arena(n_predators=0, n_prey=1)
    with pytest.raises(ValueError, match="state has 5 agents"):
        make_arena().step(ArenaState.from_positions(torch.zeros(5, 2), torch.zeros(5)), torch.zeros(5))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    cpu, gpu = make_arena(), make_arena(device="cuda")
    g = torch.Generator().manual_seed(0)
    s = cpu.random_state((4,), side=20.0, generator=g)
    a = torch.rand(4, 4, generator=g)
    n_cpu = cpu.step(s, a)
    n_gpu = gpu.step(s.to("cuda"), a.cuda())
    assert n_gpu.pos.device.type == "cuda"
    assert torch.allclose(n_gpu.pos.cpu(), n_cpu.pos, atol=1e-5)
    assert torch.allclose(gpu.observe(n_gpu)["prey"].x.cpu(), cpu.observe(n_cpu)["prey"].x, atol=1e-5)
