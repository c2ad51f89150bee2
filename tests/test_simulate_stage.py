"""Stage ``simulate``: Couzin experts -> tracks table + swarm-metrics PNG (tiny config)."""

import json

import pandas as pd
import pytest

from ppgail.data.schema import read_tracks
from ppgail.stages import simulate


@pytest.mark.parametrize("expert,n_pred", [("couzin_predator_prey", 1), ("couzin_prey", 0)])
def test_simulate_writes_tracks_metadata_and_figure(make_cfg, expert, n_pred):
    cfg = make_cfg(f"expert={expert}")
    res = simulate.run(cfg)
    assert res.tracks == simulate.Path(cfg.paths.tracks) and res.tracks.exists()
    df, meta = read_tracks(res.tracks)  # validates the schema
    ep, steps, n_prey = cfg.expert.episodes, cfg.expert.max_steps, cfg.expert.n_prey
    assert sorted(df["recording"].unique()) == [f"{expert}_{e:03d}" for e in range(ep)]
    assert len(df) == ep * (steps + 1) * (n_prey + n_pred)
    assert df.groupby("recording")["frame"].nunique().eq(steps + 1).all()
    roles = df[df.frame == 0].groupby("role", observed=True).size().to_dict()
    assert roles.get("predator", 0) == ep * n_pred and roles["prey"] == ep * n_prey
    if n_pred:
        assert (df[df.role == "predator"]["track_id"] == 0).all()
    assert df["confidence"].isna().all()
    assert df.x.between(0, cfg.env.width).all() and df.y.between(0, cfg.env.height).all()
    rec = meta["recordings"][f"{expert}_000"]
    assert rec == {"fps": 2.0, "dt": 0.5, "width": 50.0, "height": 50.0,
                   "source": "couzin", "units": "arena"}
    assert meta["simulation"]["seed"] == cfg.seed
    # consecutive frames are one step apart (speed 5 * step 0.5), except where a wall clamps
    a = df[(df.recording == f"{expert}_000") & (df.track_id == n_pred)].sort_values("frame")
    step = (a[["x", "y"]].diff().dropna() ** 2).sum(axis=1) ** 0.5
    assert (step <= 2.5 + 1e-4).all() and (step > 2.5 - 1e-3).mean() > 0.5
    # figure and summary
    assert res.figure.exists() and res.figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads(res.summary.read_text())["mean"]
    # the zonal rules align the school: far above random headings (E|mean| ~ 0.37 for 6 fish)
    assert summary["polarization"] > 0.6 and summary["sparsity"] > 0
    assert ("escape_alignment" in summary) == bool(n_pred)
    # seeded: the same config gives the same table
    df2, _ = read_tracks(simulate.run(cfg).tracks)
    pd.testing.assert_frame_equal(df, df2)


@pytest.mark.parametrize("override,field", [
    ("env.prey_speed=0", "env.prey_speed"),
    ("env.width=-50", "env.width"),
    ("env.max_turn=0", "env.max_turn"),
    ("expert.couzin.init_side=0", "expert.couzin.init_side"),
    ("expert.episodes=0", "expert.episodes"),
])
def test_bad_values_fail_clearly_and_write_nothing(make_cfg, override, field):
    cfg = make_cfg("expert=couzin_predator_prey", override)
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        simulate.run(cfg)
    assert not simulate.Path(cfg.paths.tracks).parent.exists() or not any(
        simulate.Path(cfg.paths.tracks).parent.iterdir()
    )


def test_video_expert_is_refused(make_cfg):
    with pytest.raises(ValueError, match="needs a Couzin expert"):
        simulate.run(make_cfg("expert=video"))


def test_failure_while_writing_leaves_no_half_written_file(make_cfg, monkeypatch):
    cfg = make_cfg("expert=couzin_prey")
    import pyarrow.parquet as pq

    def boom(table, where, **kw):
        with open(where, "wb") as f:
            f.write(b"PAR1 half")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", boom)
    with pytest.raises(OSError, match="disk full"):
        simulate.run(cfg)
    folder = simulate.Path(cfg.paths.tracks).parent
    assert not simulate.Path(cfg.paths.tracks).exists()
    assert list(folder.iterdir()) == []
