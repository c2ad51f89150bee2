"""Bad input a new user would try: one typed error naming the key or file, nothing written
first; from the command line one line on stderr and exit status 1 (ppgail.cli)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from _expert_tables import meta_for, random_scene

from ppgail.config import ConfigError, compose, setup_job
from ppgail.data.schema import TracksError, write_parquet_with_meta, write_tracks
from ppgail.data.tensors import DatasetError

REPO = Path(__file__).resolve().parents[1]


def _cfg(tmp_path, *ov):
    return compose(["debug=tiny", "tracker=none", *ov], root=tmp_path)


@pytest.mark.parametrize("override,key,expected", [
    ("seed=abc", "seed", "an integer >= 0"),
    ("threads=two", "threads", "an integer >= 1"),
    ("windows.length=six", "windows.length", "an integer >= 2"),
    ("windows.length=2.5", "windows.length", "an integer >= 2"),
    ("env.width=abc", "env.width", "a number > 0"),
    ("video.overlay.scale=0", "video.overlay.scale", "a number > 0"),
    ("evaluate.map_grid=0", "evaluate.map_grid", "an integer >= 2"),
    ("encoder.epochs=0", "encoder.epochs", "an integer >= 1"),
    ("train.encoder_epochs=0", "train.encoder_epochs", "an integer >= 1"),
    ("bc.batch_size=0", "bc.batch_size", "an integer >= 1"),
    ("bc.max_epochs={predator:3,pray:2}", "bc.max_epochs", "an integer >= 1, or one per role"),
    ("bc.max_epochs={predator:0}", "bc.max_epochs", "an integer >= 1, or one per role"),
    ("train.bc_weight=-1", "train.bc_weight", "a number >= 0, or one per role"),
    ("train.bc_weight={predator:10,pray:1}", "train.bc_weight", "a number >= 0, or one per role"),
    ("device=gpu", "device", "cpu or cuda"),
])
def test_bad_values_name_the_key_and_what_was_expected(tmp_path, override, key, expected):
    with pytest.raises(ConfigError, match=rf"config field {key} = .*expected {expected}"):
        setup_job(_cfg(tmp_path, override))


@pytest.mark.parametrize("override", ["seed=abc", "windows.length=six", "bc.batch_size=0"])
def test_stage_runs_refuse_bad_values_before_writing(tmp_path, override):
    from ppgail.stages import bc, simulate, tensors

    for stage in (simulate, tensors, bc):
        with pytest.raises(ConfigError):
            stage.run(_cfg(tmp_path, override))
    assert not (tmp_path / "data").exists()


def _user_tracks(tmp_path, df, meta) -> Path:
    path = tmp_path / "mine.parquet"
    write_parquet_with_meta(df, path, meta)
    return path


def _run_tensors(tmp_path, path):
    from ppgail.stages.tensors import run

    return run(_cfg(tmp_path, "expert=couzin_predator_prey", f"+expert.tracks={path}"))


def test_tracks_metadata_that_is_not_json(tmp_path):
    df = random_scene(n_prey=3, frames=20)
    path = tmp_path / "mine.parquet"
    table = pa.Table.from_pandas(df, preserve_index=False)
    pq.write_table(table.replace_schema_metadata({b"ppgail": b"{width: wide"}), path)
    with pytest.raises(TracksError, match=r"mine\.parquet: the tracks metadata .* is not JSON"):
        _run_tensors(tmp_path, path)


@pytest.mark.parametrize("change,match", [
    ({"width": "wide"}, r"metadata of recording 'a': width = 'wide', expected a finite number > 0"),
    ({"dt": None}, r"metadata of recording 'a' lacks \['dt'\]"),
    ({"fps": -3}, r"fps = -3, expected a finite number > 0"),
])
def test_tracks_metadata_with_bad_fields(tmp_path, change, match):
    df = random_scene(n_prey=3, frames=20)
    meta = meta_for(df)
    rec = meta["recordings"]["a"]
    for k, v in change.items():
        if v is None:
            del rec[k]
        else:
            rec[k] = v
    with pytest.raises(TracksError, match=match):
        _run_tensors(tmp_path, _user_tracks(tmp_path, df, meta))
    with pytest.raises(TracksError, match=match):  # and no writer accepts it either
        write_tracks(df, tmp_path / "w.parquet", meta["recordings"])


def test_all_identical_positions_are_refused_naming_the_recording(tmp_path):
    df = random_scene(recordings=("still", "b"), n_prey=3, frames=20)
    df.loc[df.recording == "still", ["x", "y"]] = 25.0
    with pytest.raises(DatasetError, match=r"recording 'still': all 80 positions are identical"):
        _run_tensors(tmp_path, _user_tracks(tmp_path, df, meta_for(df)))


def test_a_predator_far_outside_the_arena_is_refused_naming_the_track(tmp_path):
    df = random_scene(n_prey=3, frames=20)
    m = (df.recording == "b") & (df.role == "predator")
    df.loc[m, "x"] = 1e7
    with pytest.raises(DatasetError, match=r"recording 'b', track 10 \(predator\), frame 0: "
                                           r"position \(1e\+07, .*outside the 50 x 50 arena"):
        _run_tensors(tmp_path, _user_tracks(tmp_path, df, meta_for(df)))


def test_rows_out_of_order_are_counted_in_the_file_order(tmp_path):
    df = random_scene(recordings=("a", "b", "c"), n_prey=3, frames=20)
    shuffled = df.sample(frac=1.0, random_state=0).reset_index(drop=True)
    expect = int((shuffled.groupby(["recording", "track_id"], sort=False)["frame"].diff() < 0)
                 .sum())
    assert expect > 0
    res = _run_tensors(tmp_path, _user_tracks(tmp_path, shuffled, meta_for(df)))
    assert res.summary["rows_out_of_order"] == expect
    sorted_res = _run_tensors(tmp_path / "s", _user_tracks(tmp_path, df, meta_for(df)))
    assert sorted_res.summary["rows_out_of_order"] == 0
    assert sorted_res.summary["windows"] == res.summary["windows"]  # same data once sorted


# ------------------------------------------------------------------ the command line
def _cli(tmp_path, *args, **env):
    e = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", MLFLOW_DISABLE_TELEMETRY="true",
             PYTHONPATH=str(REPO / "src"))
    e.pop("HYDRA_FULL_ERROR", None)
    e.pop("PPGAIL_DEBUG", None)
    e.update(env)
    cmd = [sys.executable, *args, "tracker=none", f"paths.root={tmp_path}"]
    return subprocess.run(cmd, cwd=REPO, env=e, capture_output=True, text=True, timeout=240)


def test_cli_user_error_is_one_line_with_exit_status_1(tmp_path):
    out = _cli(tmp_path, "train.py", "seed=abc")
    assert out.returncode == 1, out.stderr[-2000:]
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert lines == ["error: config field seed = 'abc': expected an integer >= 0"], out.stderr
    assert not (tmp_path / "data").exists()


def test_cli_debug_switch_keeps_the_traceback(tmp_path):
    out = _cli(tmp_path, "-m", "ppgail.stages.tensors", "windows.length=six", PPGAIL_DEBUG="1")
    assert out.returncode == 1
    assert "Traceback" in out.stderr and "ConfigError" in out.stderr


def test_cli_bad_tracks_file_names_the_file(tmp_path):
    bad = tmp_path / "bad.parquet"
    bad.write_text(json.dumps({"not": "parquet"}))
    out = _cli(tmp_path, "-m", "ppgail.stages.tensors", "expert=video", f"expert.tracks={bad}")
    assert out.returncode == 1
    lines = [ln for ln in out.stderr.splitlines() if ln.strip() and "it/s" not in ln]
    assert len(lines) == 1 and lines[0].startswith(f"error: {bad}: not a readable Parquet file")
    assert "Traceback" not in out.stderr


def test_bugs_keep_their_traceback(tmp_path):
    """Not every exception is a user error: a bug is never hidden behind one line."""
    from ppgail.cli import user_errors

    @user_errors
    def buggy():
        return {}["missing"]

    with pytest.raises(KeyError):
        buggy()

    @user_errors
    def user():
        raise ConfigError("config field x = 1: expected 2")

    with pytest.raises(SystemExit) as ex:
        user()
    assert ex.value.code == 1


def test_numpy_is_not_reseeded_by_a_nested_stage(tmp_path):
    """setup_job seeds the global RNGs at the entry only (ppgail.config.nested_job)."""
    from ppgail.config import nested_job

    cfg = _cfg(tmp_path)
    setup_job(cfg)
    a = np.random.rand()
    setup_job(cfg)
    np.random.rand()
    with nested_job():
        setup_job(cfg)
    b = np.random.rand()
    setup_job(cfg)
    assert np.random.rand() == a and b != a
