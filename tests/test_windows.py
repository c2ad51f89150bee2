"""Windows: strict vs masked counts on tables with known gaps, id consistency, stride,
attacks CSV, split disjointness."""

import numpy as np
import pandas as pd
import pytest
from _expert_tables import meta_for, random_scene, straight_track, table

from ppgail.data.kinematics import derive_kinematics
from ppgail.data.schema import TracksError, validate_tracks
from ppgail.data.windows import (
    WindowRule,
    apply_stride,
    cap_windows,
    count_windows,
    find_windows,
    mark_attacks,
    read_attacks,
    split_windows,
    write_window_counts,
)


def _recs(df, n_predators=1):
    df = validate_tracks(df)
    return derive_kinematics(df, meta_for(df)["recordings"], n_predators=n_predators,
                             max_speed=5.0, max_turn=0.25).recordings


def _gap_table():
    """1 predator + 4 prey over frames 0..19; prey 13 is missing in frame 8.

    Usable frames (t-1, t, t+1 present): everyone 1..18, prey 13 only 1..6 and 10..18.
    """
    rows = straight_track("r", 0, "predator", range(20), (1, 1), 0, 1)
    for k, tid in enumerate((11, 12, 13, 14)):
        frames = [f for f in range(20) if not (tid == 13 and f == 8)]
        rows += [r for r in straight_track("r", tid, "prey", range(20), (5, 5 + 3 * k), 0, 1)
                 if r["frame"] in frames]
    return table(rows)


def _n(run, t):
    return max(0, run - t + 1)


def test_strict_and_masked_counts_on_a_table_with_a_known_gap():
    recs = _recs(_gap_table())
    rule = WindowRule("masked", 4, min_present=0.75, n_prey=4)
    c = count_windows(recs, rule, range(1, 16)).set_index("length")
    for t in range(1, 16):
        # strict: runs 1..6 (6 frames) and 10..18 (9 frames); masked (3 of 4 prey): 1..18
        assert c.loc[t, "strict"] == _n(6, t) + _n(9, t), t
        assert c.loc[t, "masked"] == _n(18, t), t
    # masked with every prey required behaves like strict here
    full = count_windows(recs, WindowRule("masked", 4, min_present=1.0, n_prey=4), [4])
    assert full["masked"].iloc[0] == full["strict"].iloc[0] == 3 + 6
    w = find_windows(recs, WindowRule("strict", 4, n_prey=4))
    assert w["start_frame"].tolist() == [1, 2, 3, 10, 11, 12, 13, 14, 15]
    assert (w["end_frame"] - w["start_frame"]).eq(3).all()


def test_masked_windows_never_mix_two_tracks_in_one_slot_and_strict_needs_the_same_ids():
    # prey 7 ends at frame 9, prey 8 takes over its slot from frame 11 (usable 1..8 / 12..18)
    rows = straight_track("r", 0, "predator", range(20), (1, 1), 0, 1)
    rows += straight_track("r", 3, "prey", range(20), (5, 5), 0, 1)
    rows += straight_track("r", 4, "prey", range(20), (5, 8), 0, 1)
    rows += straight_track("r", 7, "prey", range(0, 10), (5, 11), 0, 1)
    rows += straight_track("r", 8, "prey", range(11, 20), (5, 14), 0, 1)
    recs = _recs(table(rows))
    assert recs[0].n_slots == 4
    c = count_windows(recs, WindowRule("masked", 4, min_present=0.5, n_prey=3), [1, 4, 8])
    c = c.set_index("length")
    # masked: frames 1..18 all have >= 2 of 3 prey; a window may not hold usable frames of
    # both track 7 (<= 8) and track 8 (>= 12): not (s <= 8 and s + T - 1 >= 12)
    for t in (1, 4, 8):
        starts = [s for s in range(1, 19 - t + 1) if not (s <= 8 and s + t - 1 >= 12)]
        assert c.loc[t, "masked"] == len(starts), t
        assert c.loc[t, "strict"] == _n(8, t) + _n(7, t), t  # 1..8 and 12..18


def test_prey_only_masked_min_present():
    df = random_scene(recordings=("a",), n_prey=5, n_predators=0, frames=12)
    df = df[~((df.track_id == 11) & df.frame.isin([4, 5]))]  # one prey gone for 2 frames
    recs = _recs(df, n_predators=0)
    # usable 1..10 for 4 prey, prey 11 at 1..2 and 7..10
    c = count_windows(recs, WindowRule("masked", 3, min_present=0.8, n_prey=5), [3]).iloc[0]
    assert c["masked"] == _n(10, 3) and c["strict"] == _n(2, 3) + _n(4, 3)
    c = count_windows(recs, WindowRule("masked", 3, min_present=1.0, n_prey=5), [3]).iloc[0]
    assert c["masked"] == c["strict"]


def test_stride_is_greedy_per_recording():
    assert apply_stride(np.array([0, 1, 2, 3, 7, 8, 9, 12]), 3).tolist() == [0, 3, 7, 12]
    recs = _recs(_gap_table())
    w = find_windows(recs, WindowRule("strict", 4, stride=2, n_prey=4))
    assert w["start_frame"].tolist() == [1, 3, 10, 12, 14]


def test_rule_validation_messages():
    with pytest.raises(ValueError, match="windows.mode must be one of"):
        WindowRule("loose", 4, n_prey=3)
    with pytest.raises(ValueError, match="windows.min_present must be in"):
        WindowRule("masked", 4, min_present=1.5, n_prey=3)
    with pytest.raises(ValueError, match="windows.length must be >= 1"):
        WindowRule("masked", 0, n_prey=3)


def test_window_count_report_files(tmp_path):
    recs = _recs(_gap_table())
    counts = count_windows(recs, WindowRule("masked", 4, min_present=0.75, n_prey=4))
    out = write_window_counts(counts, tmp_path, chosen=4)
    back = pd.read_csv(out["paths"]["csv"])
    assert back.columns.tolist() == ["length", "strict", "masked"] and len(back) == 15
    assert back["strict"].tolist()[:3] == [15, 13, 11]
    assert out["paths"]["figure"].read_bytes()[:4] == b"\x89PNG"
    assert "[frames]" in out["figure"].axes[0].get_xlabel()


def test_attack_csv_marks_overlapping_windows(tmp_path):
    recs = _recs(_gap_table())
    w = find_windows(recs, WindowRule("strict", 4, n_prey=4))
    p = tmp_path / "attacks.csv"
    p.write_text("recording,start_frame,end_frame\nr,14,14\nother,0,100\n")
    att = read_attacks(p)
    hit = mark_attacks(w, att)
    # windows [s, s+3] containing frame 14: s = 11..14
    assert w.loc[hit, "start_frame"].tolist() == [11, 12, 13, 14]


@pytest.mark.parametrize("text,match", [
    ("recording,start,end_frame\nr,1,2\n", r"missing column\(s\) \['start_frame'\]"),
    ("recording,start_frame,end_frame\nr,1,x\n", "column 'end_frame' must hold integer frames; row 2"),
    ("recording,start_frame,end_frame\nr,5,2\n", "row 2: column 'end_frame' \\(2\\) < 'start_frame'"),
])
def test_malformed_attack_csv_names_file_and_column(tmp_path, text, match):
    p = tmp_path / "att.csv"
    p.write_text(text)
    with pytest.raises(TracksError, match=match) as e:
        read_attacks(p)
    assert str(p) in str(e.value)
    with pytest.raises(TracksError, match="no such attacks file"):
        read_attacks(tmp_path / "missing.csv")


def _footprints(w, t):
    return {(r, f) for r, s in zip(w["recording"], w["start_frame"], strict=True)
            for f in range(s - 1, s + t + 1)}


def test_split_by_recording_is_disjoint_and_seeded():
    df = random_scene(recordings=tuple("abcde"), n_prey=3, frames=15)
    recs = _recs(df)
    w = find_windows(recs, WindowRule("masked", 4, n_prey=3))
    a1, info = split_windows(w, recs, split="recording", val_fraction=0.4, length=4,
                             block_frames=None, seed=1)
    a2, _ = split_windows(w, recs, split="recording", val_fraction=0.4, length=4,
                          block_frames=None, seed=1)
    assert (a1 == a2).all() and info["used"] == "recording" and len(info["val_recordings"]) == 2
    tr, va = set(w.recording[a1 == "train"]), set(w.recording[a1 == "val"])
    assert tr and va and not tr & va and tr | va == set("abcde")


def test_split_by_time_blocks_keeps_footprints_disjoint_and_single_recording_falls_back():
    df = random_scene(recordings=("solo",), n_prey=3, frames=200)
    recs = _recs(df)
    t = 6
    w = find_windows(recs, WindowRule("masked", t, n_prey=3))
    a, info = split_windows(w, recs, split="recording", val_fraction=0.3, length=t,
                            block_frames=20, seed=0)
    assert info["used"] == "time" and "only 1 recording" in info["reason"]
    assert info["val_blocks"] == 3 and info["blocks"] == 10  # 200 frames / 20, no empty tail
    train, val = w[a == "train"], w[a == "val"]
    assert len(train) and len(val) and info["dropped"] == int((a == "drop").sum()) > 0
    assert not _footprints(train, t) & _footprints(val, t)
    b, _ = split_windows(w, recs, split="time", val_fraction=0.3, length=t, block_frames=20,
                         seed=5)
    assert (a != b).any()  # another seed, other blocks
    with pytest.raises(ValueError, match="block_frames=5 must be >= windows.length \\+ 2"):
        split_windows(w, recs, split="time", val_fraction=0.3, length=t, block_frames=5, seed=0)


def test_cap_keeps_attack_windows_and_spaces_the_rest_evenly():
    w = pd.DataFrame({"start": np.arange(100)})
    keep = np.zeros(100, bool)
    keep[[3, 4, 97]] = True
    idx = cap_windows(w, 13, keep)
    assert len(idx) == 13 and set(np.flatnonzero(keep)) <= set(idx.tolist())
    rest = [i for i in idx if not keep[i]]
    assert rest[0] == 0 and rest[-1] == 99 and np.diff(rest).max() <= 13
    assert cap_windows(w, None).tolist() == list(range(100))
    assert cap_windows(w, 500).tolist() == list(range(100))
