"""Evaluation analyses (thesis ch. 6) on tiny hand-made policies with known behaviour."""

import math

import numpy as np
import pytest
import torch

from ppgail.analysis import clusters, compare, leadership, policy_maps, prediction
from ppgail.models.policy import ModularPolicy
from ppgail.sim.arena import Arena, ArenaState
from ppgail.sim.couzin import CouzinModel, PredatorParams

HIDDEN = (8, 6, 4)


def tiny_arena(n_prey=5, n_pred=1, boundary="reflect"):
    return Arena(50.0, 50.0, n_prey, n_pred, prey_speed=5.0, pred_speed=5.0, step_size=0.5,
                 max_turn=0.25, max_speed=5.0, boundary=boundary)


def straight_policy(in_features: int) -> ModularPolicy:
    """mu = 0 for every neighbour: the aggregated action is sigmoid(0) = 0.5, a zero turn."""
    p = ModularPolicy(in_features, HIDDEN)
    with torch.no_grad():
        last = p.pin.linears[-1]
        last.weight.zero_()
        last.bias.zero_()
    return p


def mirror_policy(in_features: int, flag: bool) -> ModularPolicy:
    """Hand-set weights: PIN mu = 2 dy + 0.5 vy (odd under the mirror dy, vy -> -dy, -vy),
    AN logit = |dy| - 0.3 dx (even under the mirror)."""
    off = 1 if flag else 0
    dx, dy, vy = off + 0, off + 1, off + 3
    p = ModularPolicy(in_features, HIDDEN)
    with torch.no_grad():
        for net in (p.pin, p.an):
            for lin in net.linears:
                lin.weight.zero_()
                lin.bias.zero_()
        l0, l1, l2, l3 = p.pin.linears
        # units: relu(dy), relu(-dy), relu(vy), relu(-vy), passed through two identity layers
        l0.weight[0, dy], l0.weight[1, dy], l0.weight[2, vy], l0.weight[3, vy] = 1, -1, 1, -1
        for lin in (l1, l2):
            for k in range(4):
                lin.weight[k, k] = 1.0
        l3.weight[0, :4] = torch.tensor([2.0, -2.0, 0.5, -0.5])
        a0, a1, a2, a3 = p.an.linears
        a0.weight[0, dy], a0.weight[1, dy], a0.weight[2, dx], a0.weight[3, dx] = 1, -1, 1, -1
        for lin in (a1, a2):
            for k in range(4):
                lin.weight[k, k] = 1.0
        a3.weight[0, :4] = torch.tensor([1.0, 1.0, -0.3, 0.3])
    return p


def straight_expert(arena: Arena, steps: int):
    """Every agent swims straight at its speed from the middle of the arena."""
    a = arena.n_agents
    g = torch.Generator().manual_seed(3)
    h = (torch.rand(a, generator=g) * 2 - 1) * math.pi
    p0 = 20.0 + 10.0 * torch.rand(a, 2, generator=g)
    t = torch.arange(steps + 1, dtype=torch.float32)[:, None, None]
    u = torch.stack([torch.cos(h), torch.sin(h)], -1)
    pos = p0 + t * (arena.speed[:, None] * arena.step_size) * u
    return pos, h.expand(steps + 1, a).clone()


def test_straight_policy_has_zero_heading_error_against_straight_expert():
    arena = tiny_arena()
    pos, heading = straight_expert(arena, 6)
    pols = {"predator": straight_policy(4), "prey": straight_policy(5)}
    res = prediction.mc_prediction(arena, pols, pos, heading, None, n_samples=7,
                                   deterministic=True)
    for role in ("predator", "prey"):
        assert res.heading_err[role].shape == (7, 7)
        assert np.abs(res.heading_err[role]).max() < 1e-3
        assert res.pos_err[role].max() < 1e-3
    tab = prediction.prediction_table(res.pos_err["prey"], res.heading_err["prey"])
    assert list(tab.step) == list(range(7))
    md = prediction.table_markdown(tab, "px")
    assert "| 0 | 0.0000 ± 0.0000 | 0.00 ± 0.00 |" in md


def test_mc_one_step_position_error_bounded_by_twice_speed_times_step():
    arena = tiny_arena(n_prey=6)
    cz = CouzinModel(6, 1, predator=PredatorParams(turn_rate=0.25), width=50, height=50)
    g = torch.Generator().manual_seed(0)
    ex = cz.simulate(cz.initial_state((1,), 15.0, g), 5, g)
    torch.manual_seed(1)
    pols = {"predator": ModularPolicy(4, HIDDEN), "prey": ModularPolicy(5, HIDDEN)}
    res = prediction.mc_prediction(arena, pols, ex.pos[0], ex.heading[0], None, n_samples=64,
                                   generator=g)
    bound = 2 * 5.0 * 0.5
    for role in ("predator", "prey"):
        err = res.pos_err[role]
        assert err.shape == (64, 6)
        assert np.all(err[:, 0] == 0)
        assert np.all(err[:, 1] <= bound + 1e-4)
        assert np.all(np.diff(err, axis=1) <= bound + 1e-4)  # at most 2 v dt more per step
        assert err[:, 1].max() > 0  # the random policy does not copy the expert
        assert np.all(res.heading_err[role] <= 180.0 + 1e-4)
    assert res.pos.shape == (64, 6, 7, 2)


@pytest.mark.parametrize("flag", [None, 0.0, 1.0])
def test_mirror_symmetric_pin_gives_antisymmetric_turn_map(flag):
    pol = mirror_policy(4 if flag is None else 5, flag is not None)
    pm = policy_maps.policy_map(pol, extent=10.0, dist_scale=70.7, max_turn=0.25, speed=1.0,
                                flag=flag, n_grid=9, n_dirs=8)
    assert pm.turn_deg.shape == (9, 9) and pm.weight.shape == (9, 9)
    # mirror about the heading axis = reverse the "right" axis (columns)
    np.testing.assert_allclose(pm.turn_deg, -pm.turn_deg[:, ::-1], atol=1e-5)  # float32
    np.testing.assert_allclose(pm.weight, pm.weight[:, ::-1], atol=1e-6)
    assert np.abs(pm.turn_deg).max() > 0.5  # not trivially zero
    assert np.all(np.abs(pm.turn_deg) <= math.degrees(0.25) + 1e-9)
    # a neighbour on the focal's LEFT (negative "right") has dy > 0: mu > 0, a left turn (+)
    assert pm.turn_deg[4, 0] > 0 and pm.turn_deg[4, -1] < 0
    # the weight is sigmoid(logit): |dy| larger at the edge than on the axis
    assert pm.weight[4, 0] > pm.weight[4, 4]
    assert np.all((pm.weight > 0) & (pm.weight < 1))


def test_policy_map_rejects_wrong_layout():
    with pytest.raises(ValueError, match="flag"):
        policy_maps.policy_map(ModularPolicy(5, HIDDEN), 5.0, 70.0, 0.25, flag=None)


def test_importance_sums_to_number_of_focal_fish():
    arena = tiny_arena(n_prey=6)
    g = torch.Generator().manual_seed(0)
    st = arena.random_state((3,), side=20.0, generator=g)
    present = st.present.clone()
    present[0, 2] = False  # one prey missing in world 0
    present[1, 0] = False  # the predator missing in world 1
    st = ArenaState(st.pos, st.heading, present)
    torch.manual_seed(0)
    pols = {"predator": ModularPolicy(4, HIDDEN), "prey": ModularPolicy(5, HIDDEN)}
    w = leadership.attention_matrix(pols, arena.observe(st), arena.n_agents, 1)
    assert w.shape == (3, 7, 7)
    assert torch.all(torch.diagonal(w, dim1=-2, dim2=-1) == 0)
    imp = leadership.importance(w, "all", 1)
    n_focal = present.sum(-1).float()  # every present fish has >= 1 present neighbour here
    torch.testing.assert_close(imp.sum(-1), n_focal)
    assert torch.all(imp[0, 2] == 0) and torch.all(w[0, :, 2] == 0) and torch.all(w[0, 2] == 0)
    pred = leadership.importance(w, "predator", 1)
    torch.testing.assert_close(pred.sum(-1), torch.tensor([1.0, 0.0, 1.0]))
    shown = leadership.display_importance(imp.numpy(), power=0.5)
    assert np.allclose(shown.max(-1), 1.0) and shown.min() >= 0
    assert leadership.swarm_leader(imp[2].numpy(), 1) >= 1  # a prey, never the predator


def test_compare_table_band_fraction():
    expert = {"polarization": np.array([[0.4, 0.6], [0.4, 0.6]])}  # mean 0.5, std 0.1
    band = compare.expert_band(expert)
    assert band["polarization"] == pytest.approx((0.5, 0.1))
    src = {"polarization": np.array([[0.5, 0.9, 0.45, np.nan]])}
    tab = compare.compare_table({"expert": expert, "gail": src}, band)
    row = tab[tab.source == "gail"].iloc[0]
    assert row["in_band"] == pytest.approx(2 / 3)  # 0.5 and 0.45 in [0.4, 0.6]; NaN ignored
    assert row["mean"] == pytest.approx(np.mean([0.5, 0.9, 0.45]))
    m = compare.table_metrics(tab)
    assert m["eval_final/gail/polarization_in_band"] == pytest.approx(2 / 3)
    assert "eval_final/expert/polarization_mean" in m


def test_policy_rollout_matches_arena_kinematics():
    arena = tiny_arena(n_prey=3)
    pols = {"predator": straight_policy(4), "prey": straight_policy(5)}
    st = arena.random_state((2,), side=10.0, generator=torch.Generator().manual_seed(0))
    ro = compare.policy_rollout(arena, pols, st, 4, deterministic=True)
    assert ro.pos.shape == (2, 5, 4, 2) and ro.action.shape == (2, 4, 4)
    torch.testing.assert_close(ro.action, torch.full((2, 4, 4), 0.5))
    series = compare.metric_series(ro.pos, ro.heading, ro.present, 1)
    assert set(series) == set(compare.metric_names(1)) and series["sparsity"].shape == (2, 5)


def test_attack_concentration_and_clusters():
    rng = np.random.default_rng(0)
    h = np.concatenate([rng.normal(0, 0.1, (60, 4)), rng.normal(3, 0.1, (40, 4))])
    res = clusters.cluster_embeddings(h, n_clusters=2, seed=0)
    assert res.silhouette["kmeans"] > 0.8 and res.explained[0] > 0.9
    attack = np.r_[np.zeros(60, bool), np.ones(40, bool)]
    tab, conc = clusters.attack_concentration(res.labels["kmeans"], attack)
    assert conc and tab.attack_share.max() == pytest.approx(1.0)
    _, spread = clusters.attack_concentration(res.labels["kmeans"], rng.random(100) < 0.3)
    assert not spread
