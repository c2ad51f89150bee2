"""Stage ``encoder``: VICReg pretraining of one transition encoder per role (thesis §4.2).

    python -m ppgail.stages.encoder expert=couzin_predator_prey
    python -m ppgail.stages.encoder expert=video encoder.epochs=200

Reads the expert dataset ``paths.tensors`` (built first when missing), trains a frozen
``TransitionEncoder`` per role present on the state channels (config group ``encoder``)
and writes them to ``paths.encoder``. MLflow run (stage ``encoder``):
``encoder/<role>/{invariance,variance,covariance,loss,embedding_std,representation_std,
val_loss}`` per epoch and ``encoder_summary.json``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import hydra
from omegaconf import DictConfig

from ppgail.config import CONF_DIR, setup_job

log = logging.getLogger(__name__)


@dataclass
class EncoderStageResult:
    path: Path
    encoders: dict
    summary: dict


def run(cfg: DictConfig) -> EncoderStageResult:
    """Train and save the encoders of ``cfg.expert``; returns path, encoders, summary."""
    device = setup_job(cfg)
    from ppgail.stages.inputs import expert_dataset
    from ppgail.tracking import make_tracker
    from ppgail.train.vicreg import train_encoders

    ds = expert_dataset(cfg, device)
    tracker = make_tracker(cfg)
    with tracker.start_run(cfg, stage="encoder"):
        encoders = train_encoders(cfg, ds, device=device, tracker=tracker)
        summary = {role: r.final for role, r in encoders.results.items()}
        tracker.log_dict(summary, "encoder_summary.json")
        tracker.log_artifact(cfg.paths.encoder, artifact_path="encoder")
    for role, s in summary.items():
        log.info("encoder %s: VICReg loss %.4f (inv %.4f, var %.4f, cov %.4f), embedding std %.3f",
                 role, s["loss"], s["invariance"], s["variance"], s["covariance"],
                 s["embedding_std"])
    return EncoderStageResult(path=Path(cfg.paths.encoder), encoders=dict(encoders),
                              summary=summary)


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
