"""Fingerprinted inputs (ppgail.stages.inputs, ppgail.data.fingerprint): the config a job
runs with is the config its artefacts were built from."""

import logging
import math
import shutil
from pathlib import Path

import pandas as pd
import pytest
import torch

from ppgail.config import ConfigError, compose
from ppgail.data.fingerprint import FingerprintError, expected, is_explicit
from ppgail.data.tensors import DatasetError
from ppgail.stages import inputs


def _cfg(tmp_path, *ov):
    return compose(["debug=tiny", "tracker=none", *ov], root=tmp_path)


def _files(root: Path, kind: str) -> list[str]:
    folder = root / "data" / kind
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_windows_length_override_after_a_default_run_gives_that_length(tmp_path):
    ds4 = inputs.expert_dataset(_cfg(tmp_path), "cpu")
    assert ds4.length == 4  # debug=tiny
    cfg6 = _cfg(tmp_path, "windows.length=6")
    ds6 = inputs.expert_dataset(cfg6, "cpu")
    assert ds6.length == 6 and ds6.roles["prey"].x.shape[1] == 6
    assert ds6.meta["fingerprint"]["items"]["windows.length"] == 6
    # both datasets side by side, one simulation (the tracks do not depend on windows.*)
    assert len(_files(tmp_path, "tensors")) == 2 and len(_files(tmp_path, "tracks")) == 1
    # the encoder of the new dataset is another file too
    assert _cfg(tmp_path).paths.encoder != cfg6.paths.encoder
    # and the cached dataset is loaded again, not rebuilt
    before = Path(cfg6.paths.tensors).stat().st_mtime_ns
    assert inputs.expert_dataset(cfg6, "cpu").length == 6
    assert Path(cfg6.paths.tensors).stat().st_mtime_ns == before


def test_a_sweep_over_two_window_lengths_builds_two_datasets(tmp_path):
    """What `python train.py -m windows.length=4,6` composes: one config per job."""
    paths = set()
    for length in (4, 6):
        cfg = _cfg(tmp_path, f"windows.length={length}")
        ds = inputs.expert_dataset(cfg, "cpu")
        assert ds.length == length
        paths.add(cfg.paths.tensors)
    assert len(paths) == 2 and all(Path(p).exists() for p in paths)
    assert len(_files(tmp_path, "tensors")) == 2


def test_every_input_of_the_artefact_changes_its_fingerprint(tmp_path):
    base = _cfg(tmp_path)
    for kind, override in (("tensors", "env.max_speed=4.0"), ("tensors", "seed=3"),
                           ("tracks", "expert.n_prey=7"), ("encoder", "encoder.z_dim=5"),
                           ("encoder", "train.encoder_epochs=4"), ("bc", "bc.lr=0.01"),
                           ("encoder", "expert.max_steps=30")):  # via the tensors input
        other = _cfg(tmp_path, override)
        assert expected(base, kind).digest != expected(other, kind).digest, override
    # but not what the artefact does not depend on
    assert expected(base, "tensors").digest == expected(_cfg(tmp_path, "encoder.z_dim=5"),
                                                        "tensors").digest
    assert expected(base, "tracks").digest == expected(_cfg(tmp_path, "windows.length=6"),
                                                       "tracks").digest
    # paths never enter a fingerprint: the same data under another root has the same one
    assert expected(base, "bc").digest == expected(_cfg(tmp_path / "x"), "bc").digest


def test_an_explicit_stale_dataset_is_refused_naming_the_file_and_keys(tmp_path):
    ds = inputs.expert_dataset(_cfg(tmp_path), "cpu")
    assert ds.length == 4
    mine = tmp_path / "mine.pt"
    shutil.copy(_cfg(tmp_path).paths.tensors, mine)
    ok = _cfg(tmp_path, f"paths.tensors={mine}")
    assert is_explicit(ok, "tensors") and not is_explicit(_cfg(tmp_path), "tensors")
    assert inputs.expert_dataset(ok, "cpu").length == 4  # same config: accepted
    stat = mine.stat().st_mtime_ns
    stale = _cfg(tmp_path, f"paths.tensors={mine}", "windows.length=6", "windows.stride=2")
    with pytest.raises(FingerprintError) as err:
        inputs.expert_dataset(stale, "cpu")
    msg = str(err.value)
    assert str(mine) in msg and "paths.tensors" in msg
    assert "windows.length: file 4, config 6" in msg and "windows.stride: file 1, config 2" in msg
    assert mine.stat().st_mtime_ns == stat  # never rebuilt silently


def test_an_explicit_stale_encoder_is_refused_and_a_matching_one_is_loaded(tmp_path):
    cfg = _cfg(tmp_path)
    ds = inputs.expert_dataset(cfg, "cpu")
    enc = inputs.encoders(cfg, ds, "cpu")
    mine = tmp_path / "enc.pt"
    shutil.copy(cfg.paths.encoder, mine)
    again = inputs.encoders(_cfg(tmp_path, f"paths.encoder={mine}"), ds, "cpu")
    for role in enc:
        for a, b in zip(enc[role].state_dict().values(), again[role].state_dict().values(),
                        strict=True):
            assert torch.equal(a, b)
    with pytest.raises(FingerprintError, match=r"enc\.pt \(paths\.encoder\).*encoder\.z_dim: "
                                                r"file 4, config 3"):
        inputs.encoders(_cfg(tmp_path, f"paths.encoder={mine}", "encoder.z_dim=3"), ds, "cpu")


def test_a_corrupt_cached_dataset_is_rebuilt_and_an_explicit_one_is_an_error(tmp_path, caplog):
    cfg = _cfg(tmp_path)
    inputs.expert_dataset(cfg, "cpu")
    Path(cfg.paths.tensors).write_bytes(b"not a torch file")
    with caplog.at_level(logging.WARNING, logger="ppgail.stages.inputs"):
        ds = inputs.expert_dataset(cfg, "cpu")
    assert ds.length == 4 and "unreadable" in caplog.text and "rebuilding" in caplog.text
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(DatasetError, match=r"bad\.pt: not a readable expert dataset"):
        inputs.expert_dataset(_cfg(tmp_path, f"paths.tensors={bad}"), "cpu")


def test_a_corrupt_cached_encoder_is_retrained(tmp_path, caplog):
    cfg = _cfg(tmp_path)
    ds = inputs.expert_dataset(cfg, "cpu")
    inputs.encoders(cfg, ds, "cpu")
    Path(cfg.paths.encoder).write_bytes(b"\x00" * 10)
    with caplog.at_level(logging.WARNING, logger="ppgail.stages.inputs"):
        enc = inputs.encoders(cfg, ds, "cpu")
    assert set(enc) == {"prey"} and "unreadable" in caplog.text


@pytest.mark.parametrize("override,key", [("encoder.epochs=0", "encoder.epochs"),
                                          ("train.encoder_epochs=0", "train.encoder_epochs"),
                                          ("bc.batch_size=0", "bc.batch_size")])
def test_zero_epochs_or_batch_are_errors_before_anything_is_written(tmp_path, override, key):
    cfg = _cfg(tmp_path, override)
    with pytest.raises(ConfigError, match=rf"config field {key} = 0: expected an integer >= 1"):
        inputs.expert_dataset(cfg, "cpu")
    assert not (tmp_path / "data").exists()


def test_encoder_epochs_budget_and_the_stage_encoder(tmp_path):
    """A GAIL job trains train.encoder_epochs (tiny: 3 -> the default 3 of train.yaml) epochs;
    the encoder stage trains encoder.epochs and writes another fingerprint."""
    from ppgail.stages import encoder as encoder_stage

    cfg = _cfg(tmp_path, "train.encoder_epochs=1", "encoder.epochs=2")
    ds = inputs.expert_dataset(cfg, "cpu")
    inputs.encoders(cfg, ds, "cpu")
    from ppgail.models.checkpoint import load_checkpoint

    quick = load_checkpoint(cfg.paths.encoder)["state"]
    assert quick["fingerprint"]["items"]["encoder.epochs"] == 1
    assert len(quick["vicreg"]["prey"]) and quick["fingerprint"] == expected(cfg, "encoder").to_dict()
    res = encoder_stage.run(cfg)
    full = load_checkpoint(res.path)["state"]
    assert res.path != Path(cfg.paths.encoder)
    assert full["fingerprint"]["items"]["encoder.epochs"] == 2
    assert res.path == Path(_cfg(tmp_path, "train.encoder_epochs=null",
                                 "encoder.epochs=2").paths.encoder)


def test_bc_policies_are_cached_by_fingerprint(tmp_path):
    cfg = _cfg(tmp_path, "bc.max_epochs=2")
    ds = inputs.expert_dataset(cfg, "cpu")
    first = inputs.bc_policies(cfg, ds, "cpu")
    stamp = Path(cfg.paths.bc).stat().st_mtime_ns
    bc_file = Path(cfg.paths.bc)  # trained on first use: the bc stage's curves beside it
    history = pd.read_csv(bc_file.with_name(f"{bc_file.stem}_history.csv"))
    assert set(history.role) == {"prey"} and len(history) == 2
    assert bc_file.with_name(f"{bc_file.stem}_curves.png").stat().st_size > 0
    second = inputs.bc_policies(cfg, ds, "cpu")
    assert Path(cfg.paths.bc).stat().st_mtime_ns == stamp  # loaded, not retrained
    for a, b in zip(first["prey"].state_dict().values(), second["prey"].state_dict().values(),
                    strict=True):
        assert torch.equal(a, b)
    other = _cfg(tmp_path, "bc.max_epochs=2", "policy.hidden=[8,8,4]")
    assert other.paths.bc != cfg.paths.bc
    pol = inputs.bc_policies(other, ds, "cpu")
    shapes = [tuple(v.shape) for v in pol["prey"].state_dict().values()]
    assert shapes != [tuple(v.shape) for v in first["prey"].state_dict().values()]
    assert Path(other.paths.bc).exists()


def test_stale_simulated_tracks_at_an_explicit_path_are_refused(tmp_path):
    cfg = _cfg(tmp_path)
    inputs.ensure_tracks(cfg)
    mine = tmp_path / "tracks.parquet"
    shutil.copy(cfg.paths.tracks, mine)
    with pytest.raises(FingerprintError, match=r"expert\.n_prey: file 6, config 5"):
        inputs.ensure_tracks(_cfg(tmp_path, f"paths.tracks={mine}", "expert.n_prey=5"))


def test_video_tracks_are_hashed_by_content(tmp_path):
    """expert=video: the dataset fingerprint follows the tracks table's bytes."""
    cfg = _cfg(tmp_path, "expert=video")
    tracks = Path(cfg.expert.tracks)
    tracks.parent.mkdir(parents=True)
    tracks.write_bytes(b"one")
    a = expected(cfg, "tensors").digest
    tracks.write_bytes(b"two!")
    assert expected(cfg, "tensors").digest != a
    assert cfg.paths.tracks == cfg.video.tracks == str(tracks)  # video tracks: not addressed


def test_no_global_rng_is_drawn_or_reseeded_while_inputs_are_built(tmp_path):
    """Cold inputs (simulate, tensors, VICReg, BC) leave the global RNG where it was, so a
    trainer that initialises from it starts the same with and without caches."""
    cfg = _cfg(tmp_path, "bc.max_epochs=2")
    torch.manual_seed(123)
    ref = torch.rand(4)
    torch.manual_seed(123)
    ds = inputs.expert_dataset(cfg, "cpu")
    inputs.encoders(cfg, ds, "cpu")
    inputs.bc_policies(cfg, ds, "cpu")
    assert torch.equal(torch.rand(4), ref)
    torch.manual_seed(123)  # warm: loading (rebuilding the modules) draws nothing either
    ds = inputs.expert_dataset(cfg, "cpu")
    inputs.encoders(cfg, ds, "cpu")
    inputs.bc_policies(cfg, ds, "cpu")
    assert torch.equal(torch.rand(4), ref)


def test_same_command_cold_and_warm_gives_identical_generations(tmp_path):
    """The same tiny GAIL job from an empty data folder and over warm caches (encoder,
    dataset and tracks loaded) gives bit-identical per-generation metrics."""
    from ppgail.stages import gail

    def curves(cfg):
        rows = []
        gail.run(cfg, callback=lambda trainer, m: rows.append(
            {k: v for k, v in m.items() if not k.startswith("perf/")}))
        return rows

    cfg = _cfg(tmp_path, "train.num_generations=2")
    cold = curves(cfg)
    assert Path(cfg.paths.encoder).exists() and Path(cfg.paths.tensors).exists()
    warm = curves(_cfg(tmp_path, "train.num_generations=2"))
    assert len(cold) == len(warm) == 2
    for a, b in zip(cold, warm, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            assert a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])), k


@pytest.mark.slow
def test_video_expert_on_a_fresh_clone_runs_the_video_stages_first(tmp_path):
    """`python train.py expert=video ...` with no tracks: render the demo (at the job's arena
    size) -> detect -> track -> tensors, the way Couzin experts are simulated."""
    cfg = _cfg(tmp_path, "expert=video", "env.width=540", "env.height=540",
               "video.demo.frames=60")
    ds = inputs.expert_dataset(cfg, "cpu")
    assert Path(cfg.video.input).exists() and Path(cfg.video.tracks).exists()
    assert not Path(cfg.video.labels.dir).exists()  # no YOLO labels for a training job
    assert ds.n_predators == 1 and ds.n_prey >= 20 and len(ds) > 0
    src = next(iter(ds.meta["source"]["recordings"].values()))
    assert src["width"] == 540 and src["height"] == 540


def test_a_missing_user_video_is_an_error_naming_the_key(tmp_path):
    from ppgail.data.schema import TracksError

    cfg = _cfg(tmp_path, "expert=video", f"video.input={tmp_path}/nothing/*.mp4")
    with pytest.raises(TracksError, match=r"video\.input = .*nothing/\*\.mp4.*no such video"):
        inputs.expert_dataset(cfg, "cpu")
    assert not (tmp_path / "data").exists()


def test_detector_fingerprint_follows_the_labels_and_training_settings(tmp_path):
    from ppgail.data.fingerprint import detector

    cfg = _cfg(tmp_path, "detector=yolo")
    labels = Path(cfg.detector.train.data).parent
    (labels / "labels").mkdir(parents=True)
    (labels / "labels" / "a.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    a = detector(cfg)
    assert a.items["input.labels"] != "missing"
    assert detector(_cfg(tmp_path / "elsewhere", "detector=yolo")).items["input.labels"] == "missing"
    (labels / "labels" / "a.txt").write_text("0 0.5 0.5 0.1 0.2\n")
    b = detector(cfg)
    assert a.digest != b.digest
    assert detector(_cfg(tmp_path, "detector=yolo", "detector.train.epochs=3")).digest != b.digest
    assert detector(_cfg(tmp_path, "detector=yolo", "detector.train.name=other")).digest == b.digest
