"""Scene features, thesis eq. 2-4: invariances, permutations, a hand-computed case, masks."""

import math

import pytest
import torch

from ppgail.data.features import (
    action_from_turn,
    arena_dist_scale,
    channel_names,
    heading_from_velocity,
    neighbour_index,
    scene_features,
    turn_from_action,
    wrap_angle,
)


def _scene(n_agents=5, batch=(3,), seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    pos = torch.rand((*batch, n_agents, 2), generator=g, dtype=dtype) * 50
    vel = (torch.rand((*batch, n_agents, 2), generator=g, dtype=dtype) - 0.5) * 8
    heading = heading_from_velocity(vel)
    return pos, vel, heading


def _rot(phi, dtype=torch.float64):
    c, s = math.cos(phi), math.sin(phi)
    return torch.tensor([[c, -s], [s, c]], dtype=dtype)


@pytest.mark.parametrize("n_predators", [0, 1])
def test_rotating_and_translating_the_scene_leaves_features_unchanged(n_predators):
    pos, vel, heading = _scene()
    present = torch.ones(heading.shape, dtype=torch.bool)
    present[0, 2] = False
    ref = scene_features(pos, vel, heading, present, n_predators, dist_scale=70.0, max_speed=5.0)
    for phi, shift in ((0.7, (3.0, -11.0)), (-2.9, (100.0, 40.0)), (math.pi, (0.0, 0.0))):
        r = _rot(phi)
        pos2 = pos @ r.T + torch.tensor(shift, dtype=pos.dtype)
        vel2 = vel @ r.T
        out = scene_features(pos2, vel2, wrap_angle(heading + phi), present, n_predators,
                             dist_scale=70.0, max_speed=5.0)
        assert out.keys() == ref.keys()
        for role in ref:
            torch.testing.assert_close(out[role].x, ref[role].x, atol=1e-12, rtol=0)
            assert torch.equal(out[role].mask, ref[role].mask)


def test_permuting_prey_ids_permutes_neighbour_rows_only():
    pos, vel, heading = _scene(n_agents=5, batch=(2,))
    kw = dict(dist_scale=70.0, max_speed=5.0)
    ref = scene_features(pos, vel, heading, None, 1, **kw)
    perm = [3, 0, 2, 1]  # new prey j is old prey perm[j]
    order = torch.tensor([0] + [1 + p for p in perm])
    out = scene_features(pos[:, order], vel[:, order], heading[:, order], None, 1, **kw)
    # predator: same rows, in the new prey order
    torch.testing.assert_close(out["predator"].x, ref["predator"].x[..., perm, :], atol=0, rtol=0)
    # prey j (old perm[j]): predator row first and unchanged, then the other prey re-ordered
    old_nb = neighbour_index(5, 1)["prey"]
    for j, oj in enumerate(perm):
        new_others = [1 + perm[m] for m in range(4) if m != j]  # old agent index, new order
        rows = [0] + [old_nb[oj].tolist().index(a) for a in new_others]
        torch.testing.assert_close(out["prey"].x[:, j], ref["prey"].x[:, oj, rows], atol=0,
                                   rtol=0)
    assert torch.equal(out["prey"].x[..., 0, 0], torch.ones(2, 4, dtype=pos.dtype))  # flag


def test_hand_computed_two_fish_case_eq_2_3():
    # predator at the origin heading +y, prey at (3, 4) heading +x
    pos = torch.tensor([[0.0, 0.0], [3.0, 4.0]], dtype=torch.float64)
    vel = torch.tensor([[0.0, 2.0], [1.0, 0.0]], dtype=torch.float64)
    heading = torch.tensor([math.pi / 2, 0.0], dtype=torch.float64)
    f = scene_features(pos, vel, heading, None, 1, dist_scale=10.0, max_speed=2.0)
    # eq. 2 rotated by -pi/2: (3, 4) -> (4, -3); eq. 3: (1, 0) -> (0, -1); / 10 and / 2
    torch.testing.assert_close(f["predator"].x, torch.tensor([[[0.4, -0.3, 0.0, -0.5]]],
                               dtype=torch.float64), atol=1e-12, rtol=0)
    # prey focal heading 0: the predator at (-3, -4), velocity (0, 2) / 2, flag 1
    torch.testing.assert_close(f["prey"].x, torch.tensor([[[1.0, -0.3, -0.4, 0.0, 1.0]]],
                               dtype=torch.float64), atol=1e-12, rtol=0)
    assert f["predator"].mask.all() and f["prey"].mask.all()


def test_velocities_are_clipped_to_unit_range_and_distances_scaled_by_the_diagonal():
    assert arena_dist_scale(30.0, 40.0) == 50.0
    pos = torch.tensor([[0.0, 0.0], [30.0, 40.0], [1.0, 0.0]])
    vel = torch.tensor([[1.0, 0.0], [-20.0, 0.0], [1.0, 0.0]])
    f = scene_features(pos, vel, torch.zeros(3), None, 0, dist_scale=50.0, max_speed=5.0)
    x = f["prey"].x
    assert x.shape == (3, 2, 4)
    torch.testing.assert_close(x[0, 0], torch.tensor([0.6, 0.8, -1.0, 0.0]))  # clipped vx
    assert x.abs().max() <= 1.0


def test_missing_agents_are_masked_with_zero_features():
    pos, vel, heading = _scene(n_agents=4, batch=())
    present = torch.tensor([True, True, False, True])
    f = scene_features(pos, vel, heading, present, 1, dist_scale=70.0, max_speed=5.0)
    assert f["predator"].mask.tolist() == [[True, False, True]]
    assert f["prey"].agent_mask.tolist() == [True, False, True]
    assert not f["prey"].mask[1].any() and (f["prey"].x[1] == 0).all()  # absent focal
    # prey 0 (agent 1) sees [pred, agent 2, agent 3]: agent 2 masked with zeros
    assert f["prey"].mask[0].tolist() == [True, False, True]
    assert (f["prey"].x[0, 1] == 0).all() and f["prey"].x[0, 0, 0] == 1.0


def test_channel_names_and_shapes():
    assert channel_names("predator", 1) == ("dx", "dy", "vx", "vy")
    assert channel_names("prey", 1) == ("flag", "dx", "dy", "vx", "vy")
    assert channel_names("prey", 0) == ("dx", "dy", "vx", "vy")
    pos, vel, heading = _scene(n_agents=6, batch=(2, 3))
    f = scene_features(pos, vel, heading, None, 1, dist_scale=70.0, max_speed=5.0)
    assert f["predator"].x.shape == (2, 3, 1, 5, 4)
    assert f["prey"].x.shape == (2, 3, 5, 5, 5)
    g = scene_features(pos, vel, heading, None, 0, dist_scale=70.0, max_speed=5.0)
    assert set(g) == {"prey"} and g["prey"].x.shape == (2, 3, 6, 5, 4)
    with pytest.raises(ValueError, match="n_predators must be 0 or 1"):
        scene_features(pos, vel, heading, None, 2, dist_scale=1.0, max_speed=1.0)


def test_wrap_and_action_scaling():
    a = torch.tensor([math.pi - 0.05 - (-math.pi + 0.05), -0.1, 3 * math.pi])
    torch.testing.assert_close(wrap_angle(-a[:1]), torch.tensor([0.1]), atol=1e-6, rtol=0)
    w = wrap_angle(a)
    assert (w >= -math.pi).all() and (w < math.pi).all()
    torch.testing.assert_close(w[1:], torch.tensor([-0.1, -math.pi]), atol=1e-6, rtol=0)
    d = torch.tensor([-0.5, -0.25, 0.0, 0.125, 0.25, 0.3])
    act = action_from_turn(d, 0.25)
    torch.testing.assert_close(act, torch.tensor([0.0, 0.0, 0.5, 0.75, 1.0, 1.0]))
    torch.testing.assert_close(turn_from_action(act[1:5], 0.25), d[1:5])
