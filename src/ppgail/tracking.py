"""The MLflow run of a job (DESIGN.md "Tracking").

One store for the whole repo (``sqlite:///outputs/mlflow.db``, artifacts under
``outputs/mlartifacts``); every job, also inside a multirun, is one run with

* the flattened config as params (values over MLflow's 500-character limit are shortened;
  the whole config is always logged as the ``config.yaml`` artifact),
* the config-group choices as tags (expert, reward, stabilisers, ablation, sweep, ...),
* an explicit run name.

The client API (``MlflowClient``) is used instead of MLflow's global "active run", so jobs
that share a process (Hydra's basic launcher) can never log into each other's run.
``tracker=none`` selects :class:`NullTracker`, which accepts the same calls and does nothing.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from ppgail.config import active_stabilisers, to_container

PARAM_LIMIT = 500
CHOICE_TAGS = ("expert", "env", "reward", "discriminator", "windows", "detector", "experiment",
               "ablation", "debug", "policy", "encoder", "critic", "es")


def make_tracker(cfg: DictConfig):
    """The tracker selected by ``cfg.tracker`` (``mlflow`` or ``none``)."""
    from hydra.utils import instantiate

    return instantiate(cfg.tracker)


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """``{"a": {"b": 1}} -> {"a.b": "1"}``; lists are kept as one value."""
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.update(flatten(v, key + "."))
        else:
            out[key] = str(v)
    return out


def choice_tags(cfg: DictConfig, stage: str) -> dict[str, str]:
    """Tags of a job: the stage, its group choices, the stabilisers, the sweep."""
    tags = {"stage": stage, "stabilisers": ",".join(active_stabilisers(cfg)) or "none"}
    try:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
        choices = OmegaConf.to_container(hc.runtime.choices)
        for k in CHOICE_TAGS:
            if choices.get(k) is not None:
                tags[k] = str(choices[k])
        tags["hydra_mode"] = str(hc.mode)
        if str(hc.mode) == "RunMode.MULTIRUN":
            tags["sweep_dir"] = str(hc.sweep.dir)
            tags["job_num"] = str(hc.job.num)
    except (ValueError, AttributeError):  # no Hydra context (plain compose without hydra)
        pass
    if cfg.get("expert") is not None:
        tags.setdefault("expert", str(cfg.expert.get("name", "")))
    if cfg.get("sweep"):
        tags["sweep"] = str(cfg.sweep)
    return tags


def default_run_name(cfg: DictConfig, stage: str) -> str:
    if cfg.get("run_name"):
        return str(cfg.run_name)
    parts = [stage, str(cfg.expert.name) if cfg.get("expert") else ""]
    if cfg.get("reward") is not None and stage == "gail":
        parts.append(str(cfg.reward.mode))
    parts.append(f"s{cfg.get('seed', 0)}")
    return "-".join(p for p in parts if p)


class NullTracker:
    """``tracker=none``: the tracker interface, doing nothing."""

    run_id: str | None = None

    @contextlib.contextmanager
    def start_run(self, cfg: DictConfig | None = None, stage: str = "job",
                  run_id: str | None = None, run_name: str | None = None,
                  tags: Mapping[str, str] | None = None) -> Iterator[NullTracker]:
        yield self

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        pass

    def log_params(self, params: Mapping[str, Any]) -> None:
        pass

    def set_tags(self, tags: Mapping[str, str]) -> None:
        pass

    def log_artifact(self, path: str | os.PathLike, artifact_path: str | None = None) -> None:
        pass

    def log_figure(self, fig, name: str) -> None:
        pass

    def log_dict(self, d: Mapping, name: str) -> None:
        pass

    def logged_steps(self, key: str) -> list[int]:
        return []


class MlflowTracker(NullTracker):
    """One MLflow run per job in the repo's sqlite store."""

    def __init__(self, uri: str, artifacts: str, experiment: str = "ppgail"):
        self.uri = uri
        self.artifacts = Path(artifacts)
        self.experiment = experiment
        self.run_id = None
        self._client = None

    @property
    def client(self):
        if self._client is None:
            from mlflow.tracking import MlflowClient

            if self.uri.startswith("sqlite:///"):
                Path(self.uri[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
            self._client = MlflowClient(tracking_uri=self.uri)
        return self._client

    def experiment_id(self) -> str:
        """Get or create the experiment (retrying: parallel jobs may race on creation)."""
        from mlflow.exceptions import MlflowException

        for attempt in range(5):
            exp = self.client.get_experiment_by_name(self.experiment)
            if exp is not None:
                return exp.experiment_id
            try:
                self.artifacts.mkdir(parents=True, exist_ok=True)
                return self.client.create_experiment(
                    self.experiment, artifact_location=self.artifacts.resolve().as_uri()
                )
            except MlflowException:
                time.sleep(0.2 * (attempt + 1))
        raise RuntimeError(f"could not create MLflow experiment {self.experiment!r} in {self.uri}")

    @contextlib.contextmanager
    def start_run(self, cfg: DictConfig | None = None, stage: str = "job",
                  run_id: str | None = None, run_name: str | None = None,
                  tags: Mapping[str, str] | None = None) -> Iterator[MlflowTracker]:
        """Open a new run (or reopen ``run_id`` to resume it); close it FINISHED, FAILED or KILLED."""
        client = self.client
        all_tags = dict(choice_tags(cfg, stage)) if cfg is not None else {"stage": stage}
        all_tags.update(tags or {})
        if run_id is None:
            name = run_name or (default_run_name(cfg, stage) if cfg is not None else stage)
            run = client.create_run(self.experiment_id(), run_name=name, tags=all_tags)
            self.run_id = run.info.run_id
            if cfg is not None:
                container = to_container(cfg)
                self.log_params(flatten(container))
                self.log_dict(container, "config.yaml")
        else:
            self.run_id = run_id
            client.update_run(run_id, status="RUNNING")
            self.set_tags({"resumed": "true"})
        status = "FINISHED"
        try:
            yield self
        except KeyboardInterrupt:
            status = "KILLED"
            raise
        except BaseException:
            status = "FAILED"
            raise
        finally:
            client.set_terminated(self.run_id, status=status)

    def log_params(self, params: Mapping[str, Any]) -> None:
        from mlflow.entities import Param

        items = [Param(k[:250], str(v)[: PARAM_LIMIT - 3] + "..." if len(str(v)) > PARAM_LIMIT
                       else str(v)) for k, v in params.items()]
        for i in range(0, len(items), 100):
            self.client.log_batch(self.run_id, params=items[i:i + 100])

    def set_tags(self, tags: Mapping[str, str]) -> None:
        from mlflow.entities import RunTag

        self.client.log_batch(self.run_id, tags=[RunTag(k, str(v)) for k, v in tags.items()])

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        from mlflow.entities import Metric

        ts = int(time.time() * 1000)
        items = [Metric(k, float(v), ts, int(step or 0)) for k, v in metrics.items()]
        for i in range(0, len(items), 500):
            self.client.log_batch(self.run_id, metrics=items[i:i + 500])

    def log_artifact(self, path: str | os.PathLike, artifact_path: str | None = None) -> None:
        path = Path(path)
        if path.is_dir():
            self.client.log_artifacts(self.run_id, str(path), artifact_path)
        else:
            self.client.log_artifact(self.run_id, str(path), artifact_path)

    def log_figure(self, fig, name: str) -> None:
        self.client.log_figure(self.run_id, fig, name)

    def log_dict(self, d: Mapping, name: str) -> None:
        self.client.log_dict(self.run_id, d, name)

    def logged_steps(self, key: str) -> list[int]:
        """Steps already logged for ``key`` in this run (used by resume to avoid duplicates)."""
        return sorted(m.step for m in self.client.get_metric_history(self.run_id, key))


def _hydra_callback_base():
    from hydra.experimental.callback import Callback

    return Callback


class PrepareStoreCallback(_hydra_callback_base()):
    """Hydra callback: create the MLflow store and experiment once, before a multirun starts.

    Parallel launchers (joblib, submitit) start jobs at the same time; each would otherwise
    run MLflow's sqlite schema migrations concurrently, which races (DESIGN.md, conventions).
    """

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        tracker = config.get("tracker")
        if tracker is None or not str(tracker.get("_target_", "")).endswith("MlflowTracker"):
            return
        make_tracker(config).experiment_id()
