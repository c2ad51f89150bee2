"""ppgail.tracking against the sqlite store and against a real `mlflow server` on loopback."""

import json
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from ppgail.tracking import MlflowTracker, NullTracker, flatten, make_tracker


def test_flatten_keeps_lists_and_nests_dicts():
    assert flatten({"a": {"b": 1, "c": [1, 2]}, "d": {}}) == {"a.b": "1", "a.c": "[1, 2]",
                                                            "d": "{}"}


def test_one_run_per_job_with_params_tags_and_config(make_cfg):
    cfg = make_cfg("expert=couzin_predator_prey", "tracker=mlflow", "stabiliser=[ema,es_clip]")
    tracker = make_tracker(cfg)
    assert isinstance(tracker, MlflowTracker)
    with tracker.start_run(cfg, stage="gail") as run:
        for step in range(3):
            run.log_metrics({"eval/sinkhorn": 1.0 / (step + 1)}, step=step)
    client = MlflowClient(cfg.paths.mlflow_uri)
    got = client.get_run(tracker.run_id)
    assert got.info.status == "FINISHED"
    assert got.info.run_name == "gail-couzin_predator_prey-mean-s0"
    assert got.data.tags["expert"] == "couzin_predator_prey"
    assert got.data.tags["stabilisers"] == "ema,es_clip"
    assert got.data.params["env.width"] == "50.0"
    assert [m.step for m in client.get_metric_history(tracker.run_id, "eval/sinkhorn")] == [0, 1, 2]
    local = client.download_artifacts(tracker.run_id, "config.yaml", str(Path(cfg.paths.root)))
    assert "couzin_predator_prey" in Path(local).read_text()
    # the store lives under paths.outputs, nothing lands in the cwd
    assert (Path(cfg.paths.outputs) / "mlflow.db").exists()


def test_two_jobs_in_one_process_get_two_runs_and_a_crash_is_failed(make_cfg):
    cfg = make_cfg("tracker=mlflow")
    ids = []
    for seed in (0, 1):
        t = make_tracker(cfg)
        with t.start_run(cfg, stage="gail") as run:
            run.log_metrics({"x": seed}, step=0)
        ids.append(t.run_id)
    t = make_tracker(cfg)
    with pytest.raises(RuntimeError):
        with t.start_run(cfg, stage="gail"):
            raise RuntimeError("boom")
    client = MlflowClient(cfg.paths.mlflow_uri)
    assert len(set(ids)) == 2
    assert client.get_run(t.run_id).info.status == "FAILED"


def test_resume_reopens_the_same_run(make_cfg):
    cfg = make_cfg("tracker=mlflow")
    t = make_tracker(cfg)
    with t.start_run(cfg, stage="gail") as run:
        run.log_metrics({"eval/mmd": 1.0}, step=0)
    first = t.run_id
    t2 = make_tracker(cfg)
    with t2.start_run(cfg, stage="gail", run_id=first) as run:
        assert run.logged_steps("eval/mmd") == [0]
        run.log_metrics({"eval/mmd": 0.5}, step=1)
    assert t2.run_id == first
    assert MlflowClient(cfg.paths.mlflow_uri).get_run(first).data.tags["resumed"] == "true"


def test_null_tracker_accepts_every_call(make_cfg):
    cfg = make_cfg()
    t = make_tracker(cfg)
    assert isinstance(t, NullTracker)
    with t.start_run(cfg, stage="x") as run:
        run.log_metrics({"a": 1.0}, step=0)
        run.log_dict({"a": 1}, "a.json")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_real_mlflow_server_on_loopback(tmp_path):
    port = _free_port()
    db = tmp_path / "server.db"
    mlflow_bin = Path(sys.executable).with_name("mlflow")
    proc = subprocess.Popen(
        [str(mlflow_bin), "server", "--host", "127.0.0.1", "--port", str(port),
         "--backend-store-uri", f"sqlite:///{db}", "--default-artifact-root",
         (tmp_path / "art").as_uri(), "--workers", "1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 60
        while True:
            try:
                with urllib.request.urlopen(f"{base}/health", timeout=1) as r:
                    if r.status == 200:
                        break
            except OSError:
                if time.time() > deadline or proc.poll() is not None:
                    raise AssertionError("mlflow server did not start") from None
                time.sleep(0.3)
        tracker = MlflowTracker(uri=base, artifacts=str(tmp_path / "art"), experiment="srv")
        with tracker.start_run(None, stage="probe") as run:
            run.log_metrics({"critic/prey/gap": 0.25}, step=7)
        url = f"{base}/api/2.0/mlflow/runs/get?run_id={tracker.run_id}"
        with urllib.request.urlopen(url, timeout=5) as r:
            data = json.load(r)["run"]
        metrics = {m["key"]: (m["value"], int(m["step"])) for m in data["data"]["metrics"]}
        assert metrics["critic/prey/gap"] == (0.25, 7)
        assert data["info"]["status"] == "FINISHED"
    finally:
        import os
        import signal

        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.poll() is not None


def test_prepare_store_callback_creates_the_experiment_before_a_sweep(make_cfg):
    from ppgail.tracking import PrepareStoreCallback

    cfg = make_cfg("tracker=mlflow")
    PrepareStoreCallback().on_multirun_start(config=cfg)
    exp = MlflowClient(cfg.paths.mlflow_uri).get_experiment_by_name("ppgail")
    assert exp is not None and exp.lifecycle_stage == "active"
