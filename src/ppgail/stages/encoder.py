"""Stage ``encoder``: VICReg pretraining of one transition encoder per role (thesis §4.2).

    python -m ppgail.stages.encoder expert=couzin_predator_prey
    python -m ppgail.stages.encoder expert=video encoder.epochs=200

Reads the expert dataset ``paths.tensors`` (built first when missing), trains a frozen
``TransitionEncoder`` per role present on the state channels for ``encoder.epochs`` (config
group ``encoder``; ``train.encoder_epochs`` is the budget of a GAIL job that trains a missing
encoder itself, so this stage sets it to null) and writes them with their fingerprint to
``paths.encoder`` (content-addressed by default: ``data/encoder/<expert>-<fp>.pt``). A GAIL
job uses this encoder with ``train.encoder_epochs=null``. MLflow run (stage ``encoder``):
``encoder/<role>/{invariance,variance,covariance,loss,embedding_std,representation_std,
val_loss}`` per epoch and ``encoder_summary.json``.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from ppgail.cli import user_errors
from ppgail.config import CONF_DIR, setup_job

log = logging.getLogger(__name__)


@dataclass
class EncoderStageResult:
    path: Path
    encoders: dict
    summary: dict


def stage_config(cfg: DictConfig) -> DictConfig:
    """``cfg`` with ``train.encoder_epochs`` null: the stage trains ``encoder.epochs`` (and
    ``paths.encoder`` resolves to that encoder's fingerprint)."""
    scfg = copy.deepcopy(cfg)
    OmegaConf.set_struct(scfg, False)
    scfg.train.encoder_epochs = None
    return scfg


def run(cfg: DictConfig) -> EncoderStageResult:
    """Train and save the encoders of ``cfg.expert``; returns path, encoders, summary."""
    device = setup_job(cfg)
    from ppgail.data.fingerprint import expected
    from ppgail.stages.inputs import expert_dataset
    from ppgail.tracking import make_tracker
    from ppgail.train.vicreg import train_encoders

    cfg = stage_config(cfg)
    ds = expert_dataset(cfg, device)
    tracker = make_tracker(cfg)
    with tracker.start_run(cfg, stage="encoder"):
        encoders = train_encoders(cfg, ds, device=device, tracker=tracker,
                                  fingerprint=expected(cfg, "encoder").to_dict())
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
@user_errors
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
