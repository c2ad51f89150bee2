"""Stage ``tensors``: a tracks table -> the expert dataset (thesis §3.2, appendices A-B).

    python -m ppgail.stages.tensors expert=couzin_prey
    python -m ppgail.stages.tensors expert=couzin_predator_prey windows=strict
    python -m ppgail.stages.tensors expert=video expert.attacks_csv=data/attacks.csv

Reads ``expert.tracks`` when the expert sets it (video), else ``paths.tracks``; a missing
tracks file is made first (``ppgail.stages.expert_tracks.ensure_tracks``: simulated for Couzin
experts, the video stages for ``expert=video``). Writes

* ``paths.tensors``: the dataset (``ppgail.data.tensors.save_dataset``) with its fingerprint
  (``meta["fingerprint"]``, ``ppgail.data.fingerprint``); the default path is
  content-addressed (``data/tensors/<expert>-<fp>.pt``);
* under ``paths.reports``: ``kinematics_quantiles.csv``, ``max_speed_per_track.csv``,
  ``kinematics.png`` (appendix B table 2, figs. 35-37), ``window_counts.csv`` /
  ``window_counts.png`` (appendix A table 1, both window modes), ``windows_per_split.csv``
  and ``tensors_summary.json`` (clipped counts, split, drops, suggestions, warnings);

and logs the counts (``tensors/*``) and reports to the tracker (stage ``tensors``).
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hydra
import pandas as pd
from omegaconf import DictConfig

from ppgail.cli import user_errors
from ppgail.config import CONF_DIR, setup_job
from ppgail.data.fingerprint import expected, tracks_file
from ppgail.data.kinematics_report import write_kinematics_report
from ppgail.data.schema import atomic_path, read_tracks
from ppgail.data.tensors import BuildResult, build, save_dataset
from ppgail.data.windows import write_window_counts

log = logging.getLogger(__name__)


@dataclass
class TensorsResult:
    dataset: Path
    reports: dict[str, Path]
    summary: dict[str, Any]
    build: BuildResult


def tracks_path(cfg: DictConfig) -> Path:
    """``expert.tracks`` when set, else ``paths.tracks``."""
    return tracks_file(cfg)


def ensure_tracks(cfg: DictConfig) -> Path:
    """The tracks file, made first when missing (:func:`ppgail.stages.expert_tracks.ensure_tracks`)."""
    from ppgail.stages.expert_tracks import ensure_tracks as _ensure

    return _ensure(cfg)


def metrics_of(report: dict[str, Any], suggest: dict[str, float]) -> dict[str, float]:
    """Flat ``tensors/*`` metrics of a build report."""
    m = {
        "tensors/windows": report["windows"],
        "tensors/windows_train": report["windows_per_split"]["train"],
        "tensors/windows_val": report["windows_per_split"]["val"],
        "tensors/attack_windows": sum(report["attack_windows"].values()),
        "tensors/windows_dropped_at_split": report["windows_dropped_at_split"],
        "tensors/windows_capped": report["windows_capped"],
        "tensors/rows_out_of_order": report["rows_out_of_order"],
        "tensors/n_agents": report["n_agents"],
        "tensors/suggest_max_turn": suggest["max_turn"],
        "tensors/suggest_max_speed": suggest["max_speed"],
    }
    for role, c in report["clipped"].items():
        for k, v in c.items():
            m[f"tensors/{k}_{role}"] = v
    return {k: float(v) for k, v in m.items() if v is not None and not
            (isinstance(v, float) and math.isnan(v))}


def write_reports(res: BuildResult, cfg: DictConfig, units: str) -> tuple[dict[str, Path], dict]:
    """Every report of the stage under ``paths.reports``; returns paths and the summary."""
    out = Path(cfg.paths.reports)
    kin = write_kinematics_report(res.kinematics, out, units=units)
    wc = write_window_counts(res.counts, out, chosen=int(cfg.windows.length))
    w = res.windows
    per_split = pd.DataFrame([
        {"split": s, "windows": int((w["split"] == s).sum()),
         "attack_windows": int(((w["split"] == s) & w["attack"]).sum()),
         "recordings": int(w.loc[w["split"] == s, "recording"].nunique())}
        for s in ("train", "val")
    ])
    paths = {**{f"kinematics_{k}": v for k, v in kin["paths"].items()},
             **{f"window_counts_{k}": v for k, v in wc["paths"].items()},
             "windows_per_split": out / "windows_per_split.csv",
             "summary": out / "tensors_summary.json"}
    with atomic_path(paths["windows_per_split"]) as tmp:
        per_split.to_csv(tmp, index=False)
    summary = {**res.report, "suggest": kin["suggest"],
               "configured": {"max_turn": float(cfg.env.max_turn),
                              "max_speed": float(cfg.env.max_speed)},
               "dataset": str(cfg.paths.tensors)}
    with atomic_path(paths["summary"]) as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=str))
    figs = {"kinematics.png": kin["figure"], "window_counts.png": wc["figure"]}
    return paths, {"summary": summary, "figures": figs}


def run(cfg: DictConfig) -> TensorsResult:
    """Build and save the expert dataset of ``cfg.expert`` plus its reports."""
    setup_job(cfg)
    from ppgail.tracking import make_tracker

    path = ensure_tracks(cfg)
    df, meta = read_tracks(path, keep_order=True)  # file order: rows_out_of_order counts it
    res = build(df, meta, cfg, source=str(path), progress=True)
    res.dataset.meta["fingerprint"] = expected(cfg, "tensors").to_dict()
    ds_path = save_dataset(res.dataset, cfg.paths.tensors)
    units = ",".join(sorted({str(m.get("units", "units")) for m in meta["recordings"].values()}))
    units = units or "units"
    if "/" not in units:  # position units: speeds are per frame (dt = 1) or per time unit
        units += "/frame" if res.dataset.scaling["dt"] == 1.0 else "/time unit"
    reports, extra = write_reports(res, cfg, units)
    summary = extra["summary"]
    for msg in summary.get("warnings", []):
        log.warning(msg)
    if summary["split"].get("reason"):
        log.info(summary["split"]["reason"])
    log.info("expert dataset %s: %d windows (train %d, val %d), %d agents, T=%d, mode %s",
             ds_path, summary["windows"], summary["windows_per_split"]["train"],
             summary["windows_per_split"]["val"], summary["n_agents"], summary["length"],
             summary["mode"])
    log.info("suggested for a new video: env.max_turn=%.3f (99%% |Δθ|), env.max_speed=%.3g "
             "(upper whisker of per-track max speed)", summary["suggest"]["max_turn"],
             summary["suggest"]["max_speed"])
    tracker = make_tracker(cfg)
    import matplotlib.pyplot as plt

    with tracker.start_run(cfg, stage="tensors"):
        tracker.log_metrics(metrics_of(summary, summary["suggest"]))
        tracker.log_dict(json.loads(json.dumps(summary, default=str)), "tensors_summary.json")
        for key, p in reports.items():
            if key != "summary" and not str(p).endswith(".png"):
                tracker.log_artifact(p, artifact_path="tensors")
        for name, fig in extra["figures"].items():
            tracker.log_figure(fig, f"tensors/{name}")
    for fig in extra["figures"].values():
        plt.close(fig)
    return TensorsResult(dataset=ds_path, reports=reports, summary=summary, build=res)


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
@user_errors
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
