"""Stage ``bc``: behavioural-cloning pretraining of one policy per role (thesis §4.5).

    python -m ppgail.stages.bc expert=couzin_predator_prey
    python -m ppgail.stages.bc expert=video bc.patience=10

Reads the expert dataset ``paths.tensors`` (built first when missing), fits a
``ModularPolicy`` per role present (``policy`` and ``bc`` config groups; early stopping on
the validation split) and writes them with their fingerprint to ``paths.bc``
(content-addressed by default: ``data/bc/<expert>-<fp>.pt``; ``ppgail.stages.inputs.bc_policies``
loads it). MLflow run (stage ``bc``):
``bc/<role>/train_mse``, ``bc/<role>/val_mse`` per epoch, ``bc/<role>/baseline_mse``
(constant mean action), ``bc/<role>/best_val_mse``, and ``bc_summary.json``; the learning
curves (:mod:`ppgail.analysis.bc_curves`) beside it as ``<bc stem>_curves.png`` and
``<bc stem>_history.csv`` (epochs counted from 1 there and in the log; ``best_epoch`` of the
summary and the MLflow steps count from 0). A role stopped by ``bc.max_epochs`` before early stopping is logged
as a warning and marked ``converged: false`` in the summary.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import hydra
from omegaconf import DictConfig

from ppgail.cli import user_errors
from ppgail.config import CONF_DIR, setup_job

log = logging.getLogger(__name__)


@dataclass
class BCStageResult:
    path: Path
    policies: dict
    summary: dict
    curves: dict          # "figure" / "history": the learning curves beside paths.bc


def run(cfg: DictConfig) -> BCStageResult:
    """Train and save the BC policies of ``cfg.expert``; returns path, policies, summary."""
    device = setup_job(cfg)
    from ppgail.data.fingerprint import expected
    from ppgail.stages.inputs import expert_dataset
    from ppgail.tracking import make_tracker
    from ppgail.train.bc import train_bc

    ds = expert_dataset(cfg, device)
    tracker = make_tracker(cfg)
    with tracker.start_run(cfg, stage="bc"):
        policies = train_bc(cfg, ds, device=device, tracker=tracker,
                            fingerprint=expected(cfg, "bc").to_dict())
        summary = {
            role: {"best_val_mse": r.best_row.get("val_mse", r.best_val_mse), "baseline_mse": r.baseline_mse,
                   "train_mean_action": r.train_mean_action, "best_epoch": r.best_epoch,
                   "epochs": r.epochs, "converged": r.converged,
                   **({} if "val_attack_mse" not in r.best_row else {   # bc.attack_share
                       "best_val_attack_mse": r.best_row["val_attack_mse"],
                       "best_val_rest_mse": r.best_row["val_rest_mse"],
                       "best_stratified_val_mse": r.best_val_mse}),
                   **{f"best_{k}": r.best_row[k] for k in ("val_nll", "val_tobit") if k in r.best_row},
                   **({} if role not in policies.noise else {"noise": policies.noise[role]})}
            for role, r in policies.results.items()
        }
        tracker.log_dict(summary, "bc_summary.json")
        curves = write_curves(cfg, policies.results)
        for p in curves.values():
            tracker.log_artifact(p, artifact_path="bc")
        tracker.log_artifact(cfg.paths.bc, artifact_path="bc")
    for role, s in summary.items():
        strata = ("" if "best_val_attack_mse" not in s else
                  f"; attack frames {s['best_val_attack_mse']:.5f}, others {s['best_val_rest_mse']:.5f}, "
                  f"stratified (bc.attack_share, the early-stop criterion) {s['best_stratified_val_mse']:.5f}")
        log.info("BC %s: val MSE %.5f (constant-action baseline %.5f%s) after %d epochs, best epoch %d",
                 role, s["best_val_mse"], s["baseline_mse"], strata, s["epochs"], s["best_epoch"] + 1)
        if "noise" in s:
            n = s["noise"]
            log.info("BC %s noise (bc.fit_noise): mean action scale %.3f -> %.3f, validation "
                     "log-likelihood %.4f -> %.4f on %d frames", role, n["scale_before"],
                     n["scale_after"], n["val_ll_before"], n["val_ll_after"], n["frames"])
    return BCStageResult(path=Path(cfg.paths.bc), policies=dict(policies), summary=summary,
                         curves=curves)


def write_curves(cfg: DictConfig, results: dict) -> dict[str, Path]:
    """The learning curves of ``results`` (``{role: BCResult}``) beside the BC file
    ``paths.bc``: ``<bc stem>_curves.png`` and ``<bc stem>_history.csv``."""
    from ppgail.analysis.bc_curves import figure, history_table
    from ppgail.analysis.style import save_figure
    from ppgail.data.schema import atomic_path

    out, stem = Path(cfg.paths.bc).parent, Path(cfg.paths.bc).stem
    out.mkdir(parents=True, exist_ok=True)
    paths = {"figure": out / f"{stem}_curves.png", "history": out / f"{stem}_history.csv"}
    with atomic_path(paths["history"]) as tmp:
        history_table(results).to_csv(tmp, index=False)
    save_figure(figure(results), paths["figure"])
    return paths


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
@user_errors
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
