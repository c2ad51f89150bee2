"""Inter-group metrics on hand-built states with known values."""

import math

import numpy as np
import pytest
import torch

from ppgail.metrics import intergroup as ig


def chase(steps=5, gap=10.0, speed=1.0, pred_speed=2.0):
    """Predator at x=0 heading +x, one prey ahead at x=gap fleeing +x, a second prey far off
    at (0, 100) heading +y: pos [1, S, 3, 2]."""
    t = torch.arange(steps, dtype=torch.float64)
    pos = torch.zeros(1, steps, 3, 2, dtype=torch.float64)
    pos[0, :, 0, 0] = pred_speed * t
    pos[0, :, 1, 0] = gap + speed * t
    pos[0, :, 2] = torch.tensor([0.0, 100.0])
    heading = torch.zeros(1, steps, 3, dtype=torch.float64)
    heading[0, :, 2] = math.pi / 2
    return pos, heading, torch.ones(1, steps, 3, dtype=torch.bool)


def test_pursuit_straight_at_prey_is_one_and_away_is_minus_one():
    pos, hd, pr = chase()
    assert torch.allclose(ig.pursuit_alignment(pos, hd, pr), torch.ones(1, 5, dtype=torch.float64))
    hd2 = hd.clone()
    hd2[..., 0] = math.pi
    assert torch.allclose(ig.pursuit_alignment(pos, hd2, pr), -torch.ones(1, 5, dtype=torch.float64))
    hd2[..., 0] = math.pi / 2  # perpendicular
    assert ig.pursuit_alignment(pos, hd2, pr).abs().max() < 1e-12


def test_threatened_escape_counts_only_close_prey():
    pos, hd, pr = chase()
    esc, n = ig.threatened_escape(pos, hd, pr, radius=20.0)
    # only prey 1 (distance 10 - t) is threatened, and it flees straight away: +1
    assert torch.equal(n, torch.ones(1, 5, dtype=n.dtype))
    assert torch.allclose(esc, torch.ones(1, 5, dtype=torch.float64))
    hd2 = hd.clone()
    hd2[..., 1] = math.pi  # swims at the predator
    assert torch.allclose(ig.threatened_escape(pos, hd2, pr, 20.0)[0], -torch.ones(1, 5, dtype=torch.float64))
    # the far prey (straight "above" the predator at t=0, heading +y: fleeing) enters with a
    # huge radius; turned to +x it swims perpendicular to "away": mean (1 + 0) / 2 at t=0
    esc, n = ig.threatened_escape(pos, hd, pr, radius=1000.0)
    assert torch.equal(n, 2 * torch.ones(1, 5, dtype=n.dtype))
    assert esc[0, 0] == pytest.approx(1.0)
    hd2[..., 1] = 0.0
    hd2[..., 2] = 0.0
    assert ig.threatened_escape(pos, hd2, pr, 1000.0)[0][0, 0] == pytest.approx(0.5)


def test_no_threatened_prey_is_nan_with_count_zero_never_zero():
    pos, hd, pr = chase()
    esc, n = ig.threatened_escape(pos, hd, pr, radius=0.5)
    assert (n == 0).all() and torch.isnan(esc).all()
    s = ig.intergroup_summary(pos, hd, pr, 1, radius=0.5, contact_distance=0.5)
    assert math.isnan(s["threatened_escape_alignment_mean"]) and s["threatened_count_mean"] == 0


def test_contact_rate_and_time_to_first_contact():
    pos, hd, pr = chase(steps=10, gap=10.0)  # gap shrinks 10, 9, ..., 1
    d, j = ig.nearest_prey(pos, pr)
    assert torch.allclose(d[0], torch.arange(10, 0, -1, dtype=torch.float64))
    assert (j == 1).all()
    # contact when gap < 3.5: gaps 3, 2, 1 -> steps 7, 8, 9
    assert ig.contact_rate(pos, pr, 3.5).item() == pytest.approx(0.3)
    assert ig.time_to_first_contact(pos, pr, 3.5).item() == 7
    assert math.isnan(ig.time_to_first_contact(pos, pr, 0.5).item())
    s = ig.intergroup_summary(pos, hd, pr, 1, radius=5.0, contact_distance=0.5)
    assert s["contact_rate"] == 0 and s["contact_worlds"] == 0
    assert math.isnan(s["time_to_first_contact_mean"])


def test_turn_rate_and_prey_nearest_neighbour():
    pos, hd, pr = chase(steps=4)
    hd[0, :, 0] = torch.tensor([0.0, 0.1, 0.3, -0.3 + 2 * math.pi])  # last turn wraps to -0.6
    tr = ig.predator_turn_rate(hd, pr)
    assert torch.allclose(tr[0], torch.rad2deg(torch.tensor([0.1, 0.2, 0.6], dtype=torch.float64)))
    nn = ig.prey_nn_distances(pos, pr)
    assert math.isnan(nn[0, 0, 0])  # the predator has none
    gap = torch.linalg.vector_norm(pos[0, 0, 1] - pos[0, 0, 2])
    assert nn[0, 0, 1] == pytest.approx(float(gap)) and nn[0, 0, 2] == pytest.approx(float(gap))
    alone = pr.clone()
    alone[..., 2] = False
    assert torch.isnan(ig.prey_nn_distance(pos, alone)).all()


def test_absent_predator_or_prey_gives_nan():
    pos, hd, pr = chase()
    pr2 = pr.clone()
    pr2[0, 2, 0] = False
    p = ig.pursuit_alignment(pos, hd, pr2)
    assert torch.isnan(p[0, 2]) and torch.isfinite(p[0, [0, 1, 3, 4]]).all()
    assert torch.isnan(ig.predator_turn_rate(hd, pr2)[0, [1, 2]]).all()


def test_radii_must_be_positive_and_defaults_from_expert():
    pos, hd, pr = chase(steps=10)
    with pytest.raises(ValueError, match="evaluate.threat_radius"):
        ig.threatened_escape(pos, hd, pr, radius=0)
    with pytest.raises(ValueError, match="evaluate.contact_distance"):
        ig.contact_rate(pos, pr, -1.0)
    with pytest.raises(ValueError, match="evaluate.contact_distance"):
        ig.expert_radii(pos, pr, contact_distance=0.0)
    r, c = ig.expert_radii(pos, pr)
    assert r == pytest.approx(5.5) and c == pytest.approx(np.quantile(np.arange(1, 11), 0.05))
    assert ig.expert_radii(pos, pr, threat_radius=3.0, contact_distance=1.0) == (3.0, 1.0)


def test_series_vectorised_over_worlds():
    a, ha, pa = chase(gap=10.0)
    b, hb, pb = chase(gap=4.0)
    pos, hd, pr = torch.cat([a, b]), torch.cat([ha, hb]), torch.cat([pa, pb])
    s = ig.intergroup_series(pos, hd, pr, 1, radius=6.5, contact_distance=2.5)
    for k in ig.SERIES:
        assert s[k].shape == (2, 5), k
    one = ig.intergroup_series(b, hb, pb, 1, radius=6.5, contact_distance=2.5)
    for k in ig.SERIES:
        np.testing.assert_array_equal(s[k][1], one[k][0])
    assert s["threatened_count"][0].tolist() == [0, 0, 0, 0, 1]
