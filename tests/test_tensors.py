"""The expert dataset: exact features of a hand-built case, masks, round trip, splits,
attack oversampling, bad input, and the tensors stage end to end."""

import json
import math

import numpy as np
import pandas as pd
import pytest
import torch
from _expert_tables import meta_for, path_track, random_scene, straight_track, table

from ppgail.data.features import scene_features
from ppgail.data.schema import TracksError, write_tracks
from ppgail.data.tensors import DatasetError, build, build_dataset, load_dataset, save_dataset

D = math.hypot(50, 50)


def _cfg(make_cfg, *ov, expert="couzin_predator_prey"):
    return make_cfg(f"expert={expert}", *ov)


def test_two_fish_dataset_has_the_exact_numbers_of_eq_2_3(make_cfg):
    # predator moves +y by 1 per frame (speed 2 at dt 0.5); prey turns by +0.1 rad per frame
    n = 8
    pred = [(10.0, 10.0 + t) for t in range(n)]
    prey, p = [], np.array([14.0, 15.0])
    for t in range(n):
        prey.append(p.copy())
        p = p + [math.cos(0.1 * (t + 1)), math.sin(0.1 * (t + 1))]
    df = table(path_track("r", 0, "predator", range(n), pred) +
               path_track("r", 1, "prey", range(n), prey))
    cfg = _cfg(make_cfg, "windows.length=3", "windows.val_fraction=0")
    ds = build_dataset(df, meta_for(df), cfg)
    assert len(ds) == n - 2 - 3 + 1 and ds.n_agents == 2 and ds.n_prey == 1
    assert ds.roles["predator"].x.shape == (4, 3, 1, 1, 5)
    assert ds.roles["prey"].channels == ("flag", "dx", "dy", "vx", "vy", "action")
    b, k = 1, 2  # window 1 starts at table frame 2; its frame k is table frame 4
    f = int(ds.start_frame[b]) + k
    assert f == 4
    hp, hq = math.pi / 2, 0.1 * f  # headings (prey moved along 0.1 f into frame f)
    d = np.array(prey[f]) - np.array(pred[f])
    vq = 2 * np.array([math.cos(hq), math.sin(hq)])
    vp = np.array([0.0, 2.0])
    rot = lambda v, h: (math.cos(h) * v[0] + math.sin(h) * v[1],  # noqa: E731  eq. 3
                        -math.sin(h) * v[0] + math.cos(h) * v[1])
    ex_pred = [*(np.array(rot(d, hp)) / D), *(np.array(rot(vq, hp)) / 5.0), 0.5]
    ex_prey = [1.0, *(np.array(rot(-d, hq)) / D), *(np.array(rot(vp, hq)) / 5.0),
               0.5 + 0.5 * 0.1 / 0.25]
    torch.testing.assert_close(ds.roles["predator"].x[b, k, 0, 0].double(),
                               torch.tensor(ex_pred, dtype=torch.float64), atol=2e-5, rtol=0)
    torch.testing.assert_close(ds.roles["prey"].x[b, k, 0, 0].double(),
                               torch.tensor(ex_prey, dtype=torch.float64), atol=2e-5, rtol=0)
    torch.testing.assert_close(ds.pos[b, k].double(), torch.tensor(np.array([pred[f], prey[f]]),
                               dtype=torch.float64), atol=1e-5, rtol=0)
    assert ds.heading[b, k, 0].item() == pytest.approx(hp, abs=1e-5)
    assert ds.heading[b, k, 1].item() == pytest.approx(hq, abs=1e-5)
    assert ds.scaling == {"width": 50.0, "height": 50.0, "dist_scale": pytest.approx(D),
                          "max_speed": 5.0, "max_turn": 0.25, "dt": 0.5, "prey_speed": 5.0,
                          "pred_speed": 5.0, "step_size": 0.5}
    assert ds.track_ids[b].tolist() == [0, 1]


def test_state_channels_are_scene_features_of_the_stored_arena_state(make_cfg):
    df = random_scene(n_prey=4, frames=20)
    df = df[~((df.track_id == 12) & df.frame.isin([9]))]  # a gap: masked agent-frames
    cfg = _cfg(make_cfg, "windows.min_present=0.5")
    ds = build_dataset(df, meta_for(df), cfg)
    feats = scene_features(ds.pos, ds.vel, ds.heading, ds.present, 1,
                           dist_scale=ds.scaling["dist_scale"], max_speed=5.0)
    for r in ("predator", "prey"):
        assert torch.equal(ds.roles[r].x[..., :-1], feats[r].x)  # bit-identical: one code path
        assert torch.equal(ds.roles[r].mask, feats[r].mask)
        assert torch.equal(ds.roles[r].agent_mask, feats[r].agent_mask)
        # masked neighbours / focals: zeros, the action channel included
        assert (ds.roles[r].x[~ds.roles[r].mask] == 0).all()
    assert not ds.present.all() and (ds.pos[~ds.present] == 0).all()
    prey_act = ds.roles["prey"].x[..., -1]
    exp = ds.action[..., 1:, None].expand_as(prey_act) * ds.roles["prey"].mask
    assert torch.equal(prey_act, exp)


def test_prey_only_dataset_has_no_predator_and_no_flag(make_cfg):
    df = random_scene(n_prey=4, n_predators=0, frames=14)
    ds = build_dataset(df, meta_for(df), _cfg(make_cfg, expert="couzin_prey"))
    assert set(ds.roles) == {"prey"} and ds.n_predators == 0
    assert ds.roles["prey"].channels == ("dx", "dy", "vx", "vy", "action")
    assert ds.roles["prey"].x.shape[2:] == (4, 3, 5)


def test_masked_mode_pads_smaller_groups_to_the_largest(make_cfg):
    big = random_scene(recordings=("big",), n_prey=5, frames=12, seed=1)
    small = random_scene(recordings=("small",), n_prey=2, frames=12, seed=2)
    df = pd.concat([big, small], ignore_index=True)
    ds = build_dataset(df, meta_for(df), _cfg(make_cfg, "windows.val_fraction=0"))
    assert ds.n_agents == 6
    names = ds.meta["recordings"]
    small_w = ds.recording == names.index("small")
    assert ds.present[small_w][..., :3].all() and not ds.present[small_w][..., 3:].any()
    assert (ds.track_ids[small_w][:, 3:] == -1).all()


def test_save_load_round_trip(make_cfg, tmp_path):
    df = random_scene(frames=16)
    ds = build_dataset(df, meta_for(df), _cfg(make_cfg))
    p = save_dataset(ds, tmp_path / "sub" / "ds.pt")
    assert [q.name for q in p.parent.iterdir()] == ["ds.pt"]  # atomic: no temp file left
    back = load_dataset(p, "cpu")
    for k in ("pos", "vel", "heading", "present", "weight", "attack", "recording",
              "start_frame", "track_ids", "action"):
        assert torch.equal(getattr(back, k), getattr(ds, k)), k
    for r in ds.roles:
        assert torch.equal(back.roles[r].x, ds.roles[r].x)
        assert torch.equal(back.roles[r].mask, ds.roles[r].mask)
        assert back.roles[r].channels == ds.roles[r].channels
    assert {k: v.tolist() for k, v in back.split.items()} == \
        {k: v.tolist() for k, v in ds.split.items()}
    assert back.scaling == ds.scaling and back.n_prey == ds.n_prey == 4
    assert back.meta["config"]["windows"]["length"] == 4
    assert back.meta["report"]["windows"] == len(ds)
    assert back.meta["source"]["recordings"]["a"]["dt"] == 0.5
    if torch.cuda.is_available():
        assert load_dataset(p, "cuda").roles["prey"].x.is_cuda


def test_load_errors(tmp_path):
    with pytest.raises(DatasetError, match="no such expert dataset"):
        load_dataset(tmp_path / "nope.pt")
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(DatasetError, match="not a ppgail expert dataset"):
        load_dataset(tmp_path / "other.pt")


def test_splits_are_disjoint_seeded_and_cover_every_window(make_cfg):
    df = random_scene(recordings=tuple("abcdef"), n_prey=3, frames=12)
    cfg = _cfg(make_cfg, "windows.val_fraction=0.34")
    ds = build_dataset(df, meta_for(df), cfg)
    tr, va = set(ds.split["train"].tolist()), set(ds.split["val"].tolist())
    assert not tr & va and tr | va == set(range(len(ds)))
    rec_tr = set(ds.recording[ds.split["train"]].tolist())
    rec_va = set(ds.recording[ds.split["val"]].tolist())
    assert len(rec_va) == 2 and not rec_tr & rec_va
    again = build_dataset(df, meta_for(df), cfg)
    assert torch.equal(again.split["val"], ds.split["val"])
    vals = {tuple(build_dataset(df, meta_for(df), _cfg(make_cfg, "windows.val_fraction=0.34",
                                                       f"seed={s}")).split["val"].tolist())
            for s in range(4)}
    assert len(vals) > 1  # the seed chooses the validation recordings


def test_single_recording_is_split_by_time_blocks_and_says_so(make_cfg):
    df = random_scene(recordings=("only",), n_prey=3, frames=80)
    res = build(df, meta_for(df), _cfg(make_cfg, "windows.block_frames=12"))
    ds = res.dataset
    assert res.report["split"]["used"] == "time"
    assert "only 1 recording" in res.report["split"]["reason"]
    assert ds.split["train"].numel() and ds.split["val"].numel()
    t = ds.length
    frames = lambda idx: {f for s in ds.start_frame[idx].tolist() for f in range(s - 1, s + t + 1)}  # noqa: E731
    assert not frames(ds.split["train"]) & frames(ds.split["val"])
    assert res.report["windows_dropped_at_split"] == res.report["split"]["dropped"]


def test_attack_windows_are_oversampled_by_the_weight(make_cfg, tmp_path):
    df = random_scene(recordings=("a",), n_prey=3, frames=40)
    att = tmp_path / "att.csv"
    att.write_text("recording,start_frame,end_frame\na,5,6\n")
    cfg = _cfg(make_cfg, f"+expert.attacks_csv={att}", "+expert.attack_weight=10.0",
               "windows.val_fraction=0")
    ds = build_dataset(df, meta_for(df), cfg)
    # windows [s, s+3] overlapping frames 5..6: s = 2..6
    assert ds.start_frame[ds.attack].tolist() == [2, 3, 4, 5, 6]
    capped = build(df, meta_for(df), _cfg(make_cfg, f"+expert.attacks_csv={att}",
                                          "windows.val_fraction=0", "windows.max_windows=8"))
    assert len(capped.dataset) == 8 and capped.report["windows_capped"] == 35 - 8
    assert capped.dataset.attack.sum() == 5  # attack windows are never capped
    assert set(ds.weight[ds.attack].tolist()) == {10.0} and set(ds.weight[~ds.attack].tolist()) == {1.0}
    g = torch.Generator().manual_seed(0)
    idx = ds.sample("train", 20000, generator=g)
    na, nn = int(ds.attack.sum()), int((~ds.attack).sum())
    frac = ds.attack[idx].float().mean().item()
    assert frac == pytest.approx(10 * na / (10 * na + nn), abs=0.015)
    assert frac > 2 * na / (na + nn)
    with pytest.raises(DatasetError, match="split 'val' has no windows"):
        ds.sample("val", 3)


# ----------------------------------------------------------------------------- bad input


def _good(frames=12):
    return random_scene(recordings=("a", "b"), n_prey=3, frames=frames)


def test_bad_input_nan_duplicates_roles(make_cfg):
    cfg = _cfg(make_cfg)
    df = _good()
    nan = df.copy()
    nan.loc[7, "y"] = np.nan
    with pytest.raises(TracksError, match=r"column 'y' is NaN/inf.*recording 'a', frame 7"):
        build_dataset(nan, meta_for(df), cfg)
    dup = pd.concat([df, df.iloc[[3]]], ignore_index=True)
    with pytest.raises(TracksError, match=r"duplicate \(recording, frame, track_id\) rows.*'a'"):
        build_dataset(dup, meta_for(df), cfg)
    role = df.copy()
    role["role"] = role["role"].astype(object)
    role.loc[5, "role"] = "shark"
    with pytest.raises(TracksError, match="column 'role' has value 'shark'.*recording 'a', frame 5"):
        build_dataset(role, meta_for(df), cfg)


def test_frames_out_of_order_are_sorted_and_counted(make_cfg):
    cfg = _cfg(make_cfg)
    df = _good()
    ds = build(df, meta_for(df), cfg)
    shuffled = df.sample(frac=1.0, random_state=0).reset_index(drop=True)
    res = build(shuffled, meta_for(df), cfg)
    assert res.report["rows_out_of_order"] > 0 and ds.report["rows_out_of_order"] == 0
    assert torch.equal(res.dataset.roles["prey"].x, ds.dataset.roles["prey"].x)


def test_bad_input_missing_predator_and_too_long_windows(make_cfg):
    df = _good()
    no_pred = df[~((df.recording == "b") & (df.role == "predator"))]
    with pytest.raises(TracksError, match="recording 'b' has no predator rows.*n_predators=1"):
        build_dataset(no_pred, meta_for(df), _cfg(make_cfg))
    with pytest.raises(DatasetError, match=r"windows.length=11 needs 13 consecutive frames.*"
                                           r"longest recording 'a' has 12 frames"):
        build_dataset(df, meta_for(df), _cfg(make_cfg, "windows.length=11"))


def test_no_windows_is_an_error_not_an_empty_dataset(make_cfg):
    df = _good()
    # one prey of every recording flickers: strict (4 of 4 prey) finds no window
    df = df[~((df.track_id == 12) & (df.frame % 3 == 0))]
    with pytest.raises(DatasetError, match=r"no windows of length 4 in mode 'strict'.*"
                                           r"mode 'masked' would give \d+"):
        build_dataset(df, meta_for(df), _cfg(make_cfg, "windows=strict", "windows.length=4"))


def test_arena_and_metadata_mismatch(make_cfg):
    df = _good()
    with pytest.raises(DatasetError, match=r"dt=1 \(recording metadata\) but env.step_size=0.5"):
        build_dataset(df, meta_for(df, dt=1.0), _cfg(make_cfg))
    with pytest.raises(DatasetError, match="width=640.*env.width=50"):
        build_dataset(df, meta_for(df, width=640), _cfg(make_cfg))
    with pytest.raises(DatasetError, match=r"no metadata for recording\(s\) \['a', 'b'\]"):
        build_dataset(df, {"recordings": {}}, _cfg(make_cfg))


# ----------------------------------------------------------------------------- the stage


def test_stage_builds_dataset_and_reports_from_a_tracks_file(make_cfg):
    from ppgail.stages.tensors import run

    cfg = _cfg(make_cfg, f"+expert.tracks={make_cfg().paths.data}/mine.parquet")  # a user table
    df = random_scene(recordings=("a", "b", "c"), n_prey=3, frames=20)
    write_tracks(df, cfg.expert.tracks, recordings=meta_for(df)["recordings"])
    res = run(cfg)
    ds = load_dataset(res.dataset)
    assert len(ds) == res.summary["windows"] == 3 * (18 - 4 + 1)
    rep = res.reports
    for key in ("kinematics_quantiles", "kinematics_per_track", "kinematics_figure",
                "window_counts_csv", "window_counts_figure", "windows_per_split", "summary"):
        assert rep[key].exists(), key
    summ = json.loads(rep["summary"].read_text())
    assert summ["windows_per_split"]["train"] + summ["windows_per_split"]["val"] == len(ds)
    assert set(summ["clipped"]) == {"predator", "prey"}
    assert "max_turn" in summ["suggest"]
    split = pd.read_csv(rep["windows_per_split"])
    assert split["windows"].sum() == len(ds)


def test_stage_on_the_tiny_couzin_config_simulates_missing_tracks(make_cfg):
    pytest.importorskip("ppgail.stages.simulate")
    from ppgail.stages.tensors import run

    cfg = _cfg(make_cfg)
    res = run(cfg)
    ds = load_dataset(res.dataset)
    from pathlib import Path

    assert Path(cfg.paths.tracks).exists()
    assert ds.n_prey == 6 and ds.n_predators == 1 and ds.length == 4
    assert ds.roles["prey"].x.shape[2:] == (6, 6, 6)
    assert ds.split["train"].numel() > 0 and ds.split["val"].numel() > 0
    assert ds.present.all()  # simulation: every fish in every frame
    assert res.summary["windows"] == 2 * (41 - 2 - 4 + 1)  # 2 episodes x 41 frames, stride 1


def test_stage_on_a_video_tracks_table_with_attacks_and_clipped_speeds(make_cfg, tmp_path):
    from ppgail.data.schema import make_recording_meta
    from ppgail.stages.tensors import run

    att = tmp_path / "attacks.csv"
    att.write_text("recording,start_frame,end_frame\nclip1,110,112\n")
    cfg = make_cfg("expert=video", f"expert.attacks_csv={att}", "expert.attack_weight=5",
                   "windows.n_prey=3", "windows=strict", "windows.length=4")
    # px/frame, frames starting at 100; a 40 px jump of the predator (clipped to 10 px/frame)
    rows = straight_track("clip1", 7, "predator", range(100, 130), (500, 500), 0.3, 6.0)
    for k in range(3):
        rows += straight_track("clip1", 20 + k, "prey", range(100, 130), (900, 900 + 50 * k),
                               2.0, 4.0)
    rows[15]["x"] += 40.0  # the predator jumps at frame 115 and back at 116
    df = table(rows)
    meta = {"clip1": make_recording_meta(fps=30, dt=1.0, width=2160, height=2160, source="video",
                                         units="px/frame")}
    write_tracks(df, cfg.expert.tracks, recordings=meta)
    res = run(cfg)
    s = res.summary
    assert s["clipped"]["predator"]["speed_clipped"] == 2 and s["clipped"]["prey"]["speed_clipped"] == 0
    assert s["split"]["used"] == "time" and s["mode"] == "strict"
    ds = load_dataset(res.dataset)
    assert ds.scaling["max_speed"] == 10.0 and ds.scaling["dt"] == 1.0
    assert ds.start_frame.min() >= 101 and ds.attack.any()
    assert set(ds.weight[ds.attack].tolist()) == {5.0}
    assert (ds.vel.norm(dim=-1) <= 10.0 + 1e-4).all()
    q = pd.read_csv(res.reports["kinematics_quantiles"])
    assert (q["unit"] == "rad").any()


def test_replaying_expert_actions_in_the_arena_reproduces_the_window(make_cfg):
    """The kinematics convention is the arena's: a_t turns heading_t into heading_{t+1}."""
    arena_mod = pytest.importorskip("ppgail.sim.arena")
    # constant speed 5 (2.5 per frame at dt 0.5), turns within +-max_turn, away from walls
    df = random_scene(recordings=("a",), n_prey=3, frames=12, speed=2.5, turn_sd=0.08,
                      reflect=False)  # no wall turns (they exceed max_turn)
    cfg = _cfg(make_cfg, "windows.length=8", "windows.val_fraction=0")
    ds = build_dataset(df, meta_for(df), cfg)
    arena = arena_mod.Arena.from_cfg(cfg.env, n_prey=ds.n_prey, n_predators=1)
    state = arena_mod.ArenaState.from_positions(ds.pos[:, 0], ds.heading[:, 0], ds.present[:, 0])
    for t in range(ds.length - 1):
        state = arena.step(state, ds.action[:, t])
        torch.testing.assert_close(state.pos, ds.pos[:, t + 1], atol=1e-4, rtol=0)
        torch.testing.assert_close(torch.cos(state.heading), torch.cos(ds.heading[:, t + 1]),
                                   atol=1e-4, rtol=0)


def test_strict_mode_keeps_exactly_n_prey_and_compacts_their_slots(make_cfg):
    # 5 prey tracks; track 12 leaves after frame 9 (frame 9: 5 prey rows, one not usable);
    # strict with N=4 keeps frames 10..22
    df = random_scene(recordings=("a",), n_prey=5, frames=24)
    df = df[~((df.track_id == 12) & (df.frame > 9))]
    cfg = _cfg(make_cfg, "windows=strict", "windows.length=4", "windows.n_prey=4",
               "windows.val_fraction=0")
    ds = build_dataset(df, meta_for(df), cfg)
    assert ds.n_agents == 5 and ds.present.all()
    assert ds.start_frame.tolist() == list(range(10, 20))  # T=4 inside frames 10..22
    assert (ds.track_ids == torch.tensor([10, 11, 13, 14, 15])).all()
