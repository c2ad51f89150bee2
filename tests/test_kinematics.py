"""Derived kinematics: backward-difference velocity, heading, wrapped Δθ, clipping, slots,
usable frames and the appendix B quantile report."""

import math

import numpy as np
import pandas as pd
import pytest
from _expert_tables import meta_for, path_track, straight_track, table

from ppgail.data.kinematics import derive_kinematics
from ppgail.data.kinematics_report import (
    quantile_table,
    suggestions,
    upper_whisker,
    write_kinematics_report,
)
from ppgail.data.schema import TracksError, validate_tracks


def _kin(df, n_predators=0, max_speed=5.0, max_turn=0.25, dt=0.5):
    df = validate_tracks(df)
    return derive_kinematics(df, meta_for(df, dt=dt)["recordings"], n_predators=n_predators,
                             max_speed=max_speed, max_turn=max_turn)


def test_velocity_is_the_backward_difference_over_dt_and_heading_its_angle():
    rows = straight_track("r", 1, "prey", range(5), (10, 10), math.radians(30), 2.0)
    rows += straight_track("r", 2, "prey", range(5), (20, 20), math.radians(-120), 1.0)
    rec = _kin(table(rows)).recordings[0]
    assert rec.n_frames == 5 and rec.n_slots == 2
    assert rec.has_state[:, 0].tolist() == [False, True, True, True, True]  # no velocity at t=0
    assert rec.usable[:, 0].tolist() == [False, True, True, True, False]  # no action at the end
    np.testing.assert_allclose(rec.vel[1:, 0], [[4 * math.cos(math.pi / 6),
                                                4 * math.sin(math.pi / 6)]] * 4, atol=1e-4)
    np.testing.assert_allclose(rec.heading[1:, 1], math.radians(-120), atol=1e-5)
    np.testing.assert_allclose(rec.action[1:4], 0.5, atol=1e-4)  # straight: no turn
    assert (rec.vel[0] == 0).all() and np.isnan(rec.turn[0]).all()


def test_heading_is_carried_forward_while_the_fish_does_not_move():
    pts = [(0, 0), (0, 0), (1, 0), (1, 1), (1, 1), (1, 1), (0, 1)]
    rec = _kin(table(path_track("r", 1, "prey", range(7), pts) +
                     straight_track("r", 2, "prey", range(7), (5, 5), 0, 1))).recordings[0]
    h = rec.heading[:, 0]
    # t=1 stands still before any motion: the first heading of the run (0) is used
    np.testing.assert_allclose(h[1:], [0, 0, math.pi / 2, math.pi / 2, math.pi / 2, math.pi],
                               atol=1e-6)
    np.testing.assert_allclose(rec.turn[1:6, 0], [0, math.pi / 2, 0, 0, math.pi / 2], atol=1e-6)
    assert rec.speed_raw[4, 0] == 0


def test_turn_wraps_across_plus_minus_pi():
    # moving left, heading just below +pi, then just above -pi: a +0.1 rad turn, not -2pi+0.1
    h = [math.pi - 0.05, math.pi - 0.05, -math.pi + 0.05, -math.pi + 0.15, math.pi - 0.05]
    pts = [np.zeros(2)]
    for a in h:
        pts.append(pts[-1] + [math.cos(a), math.sin(a)])
    rows = path_track("r", 1, "prey", range(6), [p + 25 for p in pts])
    rows += straight_track("r", 2, "prey", range(6), (5, 5), 0, 1)
    rec = _kin(table(rows), max_turn=0.25).recordings[0]
    np.testing.assert_allclose(rec.turn[1:5, 0], [0.0, 0.1, 0.1, -0.2], atol=1e-5)
    np.testing.assert_allclose(rec.action[1:5, 0], [0.5, 0.7, 0.7, 0.1], atol=1e-4)


def test_speeds_and_turns_beyond_the_limits_are_clipped_and_counted_per_role():
    # predator: a jump of 20 units in one frame (speed 40 with dt 0.5) and a sharp turn
    pts = [(10, 10), (11, 10), (12, 10), (32, 10), (33, 10), (33, 11), (33, 12)]
    rows = path_track("r", 0, "predator", range(7), pts)
    rows += straight_track("r", 1, "prey", range(7), (5, 5), 0, 2.5)  # speed 5: not clipped
    kin = _kin(table(rows), n_predators=1, max_speed=5.0, max_turn=0.25)
    rec = kin.recordings[0]
    assert rec.slot_role.tolist() == ["predator", "prey"]
    np.testing.assert_allclose(rec.vel[3, 0], [5.0, 0.0], atol=1e-5)  # direction kept
    assert rec.speed_raw[3, 0] == pytest.approx(40.0)
    assert kin.counts["predator"]["speed_clipped"] == 1
    assert kin.counts["prey"]["speed_clipped"] == 0
    # the pi/2 turn at t=4 saturates the action at 1 and is counted
    assert rec.action[4, 0] == 1.0 and kin.counts["predator"]["turn_clipped"] == 1
    assert kin.counts["prey"]["turn_clipped"] == 0
    assert kin.counts["predator"]["states"] == 6 and kin.counts["predator"]["actions"] == 5


def test_slots_predator_first_prey_by_track_id_with_id_turnover():
    rows = straight_track("r", 50, "predator", range(12), (1, 1), 0, 1)
    rows += straight_track("r", 9, "prey", range(12), (5, 5), 0, 1)
    rows += straight_track("r", 3, "prey", range(12), (5, 9), 0, 1)
    rows += straight_track("r", 7, "prey", range(0, 5), (5, 13), 0, 1)  # dies ...
    rows += straight_track("r", 8, "prey", range(6, 12), (5, 17), 0, 1)  # ... another is born
    rec = _kin(table(rows), n_predators=1).recordings[0]
    assert rec.n_slots == 4  # 1 predator + the largest prey group alive at once (3)
    assert rec.tid[0].tolist() == [50, 3, 7, 9]
    assert rec.tid[8].tolist() == [50, 3, 8, 9]  # track 8 reuses the slot of track 7
    assert rec.tid[5, 2] == -1 and not rec.present[5, 2]
    assert rec.seg[4, 2] != rec.seg[8, 2] and rec.seg[0, 1] == rec.seg[11, 1]
    # a gap: usable needs t-1, t, t+1 of the same track
    assert rec.usable[:, 2].tolist() == [False, True, True, True, False, False, False,
                                         True, True, True, True, False]


def test_bad_predator_configurations_give_clear_errors():
    two = table(straight_track("r", 0, "predator", range(4), (1, 1), 0, 1) +
                straight_track("r", 1, "predator", range(2, 6), (1, 5), 0, 1) +
                straight_track("r", 2, "prey", range(6), (5, 5), 0, 1))
    with pytest.raises(TracksError, match=r"recording 'r', frame 2: 2 predator rows \(tracks \[0, 1\]"):
        _kin(two, n_predators=1)
    none = table(straight_track("q", 2, "prey", range(6), (5, 5), 0, 1))
    with pytest.raises(TracksError, match="recording 'q' has no predator rows.*n_predators=1"):
        _kin(none, n_predators=1)
    with pytest.raises(TracksError, match="recording 'r' has 2 predator track.*prey-only"):
        _kin(two, n_predators=0)


def test_quantile_report_matches_known_turns_and_writes_csv_and_png(tmp_path):
    # 1000 turns of a prey: |Δθ| uniform on a known grid; quantiles are those of the grid
    rng = np.random.default_rng(0)
    turns = rng.permutation(np.linspace(-0.3, 0.3, 401))
    h = np.concatenate([[0.0], np.cumsum(turns)])
    pts = [np.zeros(2)]
    for a in h:
        pts.append(pts[-1] + [math.cos(a), math.sin(a)])
    rows = path_track("r", 1, "prey", range(len(pts)), [p + 300 for p in pts])
    rows += straight_track("r", 2, "prey", range(len(pts)), (0, 0), 0, 3)
    df = validate_tracks(table(rows))
    kin = derive_kinematics(df, meta_for(df, dt=1.0, width=2000, height=2000)["recordings"],
                            n_predators=0, max_speed=10.0, max_turn=0.314)
    t = quantile_table(kin)
    row = t[(t.quantity == "abs_turn") & (t.role == "prey") & np.isclose(t["quantile"], 0.99)]
    expect = np.quantile(np.abs(np.concatenate([turns, [0.0] * 401])), 0.99)
    assert row["value"].iloc[0] == pytest.approx(expect, abs=1e-4)
    assert row["degrees"].iloc[0] == pytest.approx(math.degrees(expect), abs=1e-2)
    ms = t[(t.quantity == "track_max_speed") & (t.role == "prey") & np.isclose(t["quantile"], 0.5)]
    assert ms["value"].iloc[0] == pytest.approx(2.0, abs=1e-3)  # median of {1, 3}
    assert suggestions(t)["max_turn"] == pytest.approx(expect, abs=1e-4)
    out = write_kinematics_report(kin, tmp_path, units="px/frame")
    q = pd.read_csv(out["paths"]["quantiles"])
    assert set(q["quantity"]) >= {"abs_turn", "track_max_speed"}
    per = pd.read_csv(out["paths"]["per_track"])
    assert sorted(per["max_speed"].round(3)) == [1.0, 3.0]
    assert out["paths"]["figure"].read_bytes()[:4] == b"\x89PNG"
    labels = [a.get_xlabel() for a in out["figure"].axes]
    assert any("[deg]" in s for s in labels) and any("px/frame" in s for s in labels)


def test_upper_whisker():
    x = np.array([1, 2, 3, 4, 100.0])
    assert upper_whisker(x) == 4.0
    assert math.isnan(upper_whisker(np.array([])))


def test_a_fish_that_never_moves_gets_heading_zero_and_is_counted():
    rows = path_track("r", 1, "prey", range(4), [(3, 3)] * 4)
    rows += straight_track("r", 2, "prey", range(4), (5, 5), 1.0, 1)
    kin = _kin(table(rows))
    rec = kin.recordings[0]
    assert (rec.heading[:, 0] == 0).all() and rec.stationary[:, 0].tolist() == [False, True,
                                                                                True, True]
    assert kin.counts["prey"]["stationary"] == 3
    np.testing.assert_allclose(rec.heading[1:, 1], 1.0, atol=1e-6)
