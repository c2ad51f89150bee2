"""Swarm metrics (thesis §6.1) against hand-computed scenes."""

import math

import pytest
import torch

from ppgail.metrics.swarm import (
    angular_momentum,
    escape_alignment,
    largest_cluster,
    milling,
    nearest_prey_distance,
    polarization,
    predator_prey_distance,
    sparsity,
    swarm_metrics,
)


def circle(n=8, radius=3.0, center=(10.0, -2.0), sense=1.0):
    phi = torch.arange(n) * 2 * math.pi / n
    pos = torch.stack([center[0] + radius * phi.cos(), center[1] + radius * phi.sin()], -1)
    heading = phi + sense * math.pi / 2  # tangential
    return pos, heading


def test_polarization_aligned_is_one_and_opposite_groups_zero():
    h = torch.full((5,), 0.7)
    assert polarization(h).item() == pytest.approx(1.0, abs=1e-6)
    opp = torch.tensor([0.3, 0.3, 0.3 + math.pi, 0.3 + math.pi])
    assert polarization(opp).item() == pytest.approx(0.0, abs=1e-6)
    # two agents at right angles: |(1,0)+(0,1)|/2 = sqrt(2)/2
    assert polarization(torch.tensor([0.0, math.pi / 2])).item() == pytest.approx(math.sqrt(0.5), abs=1e-6)


def test_milling_circle_tangential_is_one_and_opposite_senses_cancel():
    pos, h = circle()
    assert milling(pos, h).item() == pytest.approx(1.0, abs=1e-5)
    assert polarization(h).item() == pytest.approx(0.0, abs=1e-5)
    # radius 3, unit velocity: |mean r x v| = 3 arena units
    assert angular_momentum(pos, h).item() == pytest.approx(3.0, abs=1e-5)
    # clockwise also gives 1 (absolute value)
    pos2, h2 = circle(sense=-1.0)
    assert milling(pos2, h2).item() == pytest.approx(1.0, abs=1e-5)
    # two concentric groups rotating in opposite senses: 0, but each agent rotates
    pa, ha = circle(8, 3.0, (0.0, 0.0), 1.0)
    pb, hb = circle(8, 3.0, (0.0, 0.0), -1.0)
    pos, h = torch.cat([pa, pb]), torch.cat([ha, hb])
    assert milling(pos, h).item() == pytest.approx(0.0, abs=1e-5)
    assert angular_momentum(pos, h).item() == pytest.approx(0.0, abs=1e-5)
    assert angular_momentum(pos, h, individual=True).item() == pytest.approx(3.0, abs=1e-5)
    # radial motion (all outwards) has no angular momentum
    phi = torch.arange(6) * 2 * math.pi / 6
    assert milling(torch.stack([phi.cos(), phi.sin()], -1), phi).item() == pytest.approx(0.0, abs=1e-6)


def test_sparsity_is_mean_distance_to_centre():
    pos = torch.tensor([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0], [4.0, 3.0]])  # centre (2, 1.5)
    assert sparsity(pos).item() == pytest.approx(2.5, abs=1e-6)
    assert sparsity(torch.ones(3, 2)).item() == 0.0


def test_masks_exclude_missing_agents_and_predator():
    h = torch.tensor([2.0, 0.0, 0.0, math.pi])  # agent 3 opposes the others
    present = torch.tensor([True, True, True, False])
    # mean of (cos 2, sin 2), (1, 0), (1, 0): sqrt(5 + 4 cos 2) / 3
    assert polarization(h, present).item() == pytest.approx(math.sqrt(5 + 4 * math.cos(2.0)) / 3, abs=1e-6)
    # n_predators=1 drops agent 0 as well
    assert polarization(h, present, n_predators=1).item() == pytest.approx(1.0, abs=1e-6)
    pos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [100.0, 100.0]])
    assert sparsity(pos, present).item() == pytest.approx((4 / 3 + 1 / 3 + 5 / 3) / 3, abs=1e-5)
    none = torch.zeros(4, dtype=torch.bool)
    assert math.isnan(polarization(h, none).item())


def test_predator_distances():
    # predator at origin, prey at distance 3, 4, 5 and a missing one at distance 1
    pos = torch.tensor([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [3.0, 4.0], [1.0, 0.0]])
    present = torch.tensor([True, True, True, True, False])
    assert predator_prey_distance(pos, present).item() == pytest.approx(4.0, abs=1e-6)
    assert nearest_prey_distance(pos, present).item() == pytest.approx(3.0, abs=1e-6)
    assert nearest_prey_distance(pos).item() == pytest.approx(1.0, abs=1e-6)
    gone = present.clone()
    gone[0] = False  # no predator in this frame
    assert math.isnan(nearest_prey_distance(pos, gone).item())
    with pytest.raises(ValueError, match="n_predators=1"):
        nearest_prey_distance(pos, present, n_predators=0)


def test_escape_alignment_plus_minus_one():
    pred = torch.tensor([[5.0, 5.0]])
    prey = torch.tensor([[8.0, 5.0], [5.0, 1.0], [1.0, 9.0]])
    pos = torch.cat([pred, prey])
    away = torch.atan2(prey[:, 1] - 5.0, prey[:, 0] - 5.0)
    h_away = torch.cat([torch.tensor([0.0]), away])
    assert escape_alignment(pos, h_away).item() == pytest.approx(1.0, abs=1e-6)
    h_towards = torch.cat([torch.tensor([0.0]), away + math.pi])
    assert escape_alignment(pos, h_towards).item() == pytest.approx(-1.0, abs=1e-6)
    h_side = torch.cat([torch.tensor([0.0]), away + math.pi / 2])
    assert escape_alignment(pos, h_side).item() == pytest.approx(0.0, abs=1e-6)
    # the predator's own heading does not matter
    h2 = h_away.clone()
    h2[0] = 2.0
    assert escape_alignment(pos, h2).item() == pytest.approx(1.0, abs=1e-6)


def test_batched_over_batch_and_time_matches_per_frame():
    g = torch.Generator().manual_seed(0)
    pos = torch.rand(3, 7, 6, 2, generator=g) * 20
    h = (torch.rand(3, 7, 6, generator=g) * 2 - 1) * math.pi
    present = torch.rand(3, 7, 6, generator=g) > 0.2
    present[..., 0] = True
    present[..., 1] = True
    out = swarm_metrics(pos, h, present, n_predators=1)
    assert set(out) == {"polarization", "milling", "angular_momentum", "sparsity",
                        "predator_prey_distance", "nearest_prey_distance", "escape_alignment"}
    for k, v in out.items():
        assert v.shape == (3, 7), k
    for b, t in [(0, 0), (2, 5), (1, 3)]:
        one = swarm_metrics(pos[b, t], h[b, t], present[b, t], n_predators=1)
        for k in out:
            assert out[k][b, t].item() == pytest.approx(one[k].item(), abs=1e-5), k


def test_largest_cluster():
    # cluster A: 0,1,2 chained (links < 1.5); cluster B: 3,4; agent 5 alone
    pos = torch.tensor([[0.0, 0], [1, 0], [2, 0], [10, 0], [11, 0], [20, 0]])
    m = largest_cluster(pos, 1.5)
    assert m.tolist() == [True, True, True, False, False, False]
    # a chain of 6 linked only through neighbours (needs transitive closure)
    chain = torch.stack([torch.arange(6.0), torch.zeros(6)], -1)
    assert largest_cluster(chain, 1.01).all()
    # removing agent 1 splits the chain at 0 | 2..5
    present = torch.tensor([True, False, True, True, True, True])
    assert largest_cluster(chain, 1.01, present).tolist() == [False, False, True, True, True, True]
    # batched
    both = torch.stack([pos, chain])
    mb = largest_cluster(both, 1.5)
    assert mb.shape == (2, 6) and mb[0].tolist() == m.tolist() and mb[1].all()


def test_swarm_means_average_every_axis_and_drop_metrics_without_a_value():
    from ppgail.metrics.swarm import swarm_means, swarm_metrics

    g = torch.Generator().manual_seed(0)
    pos, heading = torch.randn(3, 5, 6, 2, generator=g), torch.randn(3, 5, 6, generator=g)
    means = swarm_means(pos, heading, None, 1)
    full = swarm_metrics(pos, heading, None, 1)
    assert set(means) == set(full)
    for k, v in full.items():
        assert means[k] == pytest.approx(float(torch.nanmean(v.double())))
    absent = torch.zeros(3, 5, 6, dtype=torch.bool)  # nobody present: no metric has a value
    assert swarm_means(pos, heading, absent, 1) == {}
