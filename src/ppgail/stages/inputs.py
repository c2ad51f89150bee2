"""The inputs of the learning jobs, resolved by running the stages that make them.

    ds = expert_dataset(cfg, device)          # tracks -> tensors (simulated / video stages first)
    enc = encoders(cfg, ds, device)           # {role: frozen TransitionEncoder} (VICReg)
    pols = bc_policies(cfg, ds, device)       # {role: ModularPolicy} (behavioural cloning)

Every artefact is fingerprinted (``ppgail.data.fingerprint``): the default paths are
content-addressed (``data/tensors/<expert>-<fp>.pt``), so a job finds the artefact of its own
config or builds it; a file the user pointed at (``paths.tensors=...``) that was built from
another config is refused with the differing keys named (:class:`FingerprintError`), never
rebuilt silently. A corrupt cached file is rebuilt with a warning; a corrupt file the user
pointed at is an error naming it. Nested stages run inside :func:`ppgail.config.nested_job`:
they never reseed the global RNG of the job that asked for them.
"""

from __future__ import annotations

import copy
import logging
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from ppgail.config import nested_job, validate_config
from ppgail.data.fingerprint import FingerprintError, encoder_epochs, expected, is_explicit
from ppgail.stages.expert_tracks import ensure_tracks, stale, unreadable

log = logging.getLogger(__name__)

__all__ = ["FingerprintError", "bc_policies", "encoders", "ensure_tracks", "expert_dataset"]


# ----------------------------------------------------------------------------- tensors
def expert_dataset(cfg: DictConfig, device: torch.device | str = "cpu"):
    """The expert dataset of ``cfg`` (``paths.tensors``), built by the tensors stage when
    missing or stale (which makes the tracks first: :func:`ensure_tracks`)."""
    from ppgail.data.tensors import DatasetError, load_dataset

    validate_config(cfg)
    ensure_tracks(cfg)
    path = Path(cfg.paths.tensors)
    if path.exists():
        try:
            ds = load_dataset(path, device)
        except DatasetError as e:
            unreadable(path, e, cfg, "tensors")
        else:
            if not stale(path, ds.meta.get("fingerprint"), "tensors", cfg, "expert dataset"):
                return ds
    log.info("expert dataset %s missing: running the tensors stage first", path)
    from ppgail.stages import tensors as tensors_stage

    with nested_job():
        tensors_stage.run(cfg)
    return load_dataset(path, device)


# ----------------------------------------------------------------------------- modules
def _load_modules(cfg: DictConfig, kind: str, loader, ds, device):
    """``loader(path, ds, device)`` of a fingerprint-matching ``paths.<kind>``, else None."""
    from ppgail.models.checkpoint import CheckpointError, load_checkpoint

    path = Path(cfg.paths[kind])
    if not path.exists():
        return None
    try:
        stored = load_checkpoint(path).get("state", {}).get("fingerprint")
        if stale(path, stored, kind, cfg, f"{kind} checkpoint"):
            return None
        return loader(path, ds=ds, device=device)
    except CheckpointError as e:
        if "does not match the current data" in str(e) and not is_explicit(cfg, kind):
            log.warning("%s: %s; rebuilding it", path, e)
            return None
        unreadable(path, e, cfg, kind)
        return None


def encoder_config(cfg: DictConfig) -> DictConfig:
    """``cfg`` with ``encoder.epochs`` set to the epochs this job trains
    (:func:`ppgail.data.fingerprint.encoder_epochs`)."""
    ecfg = copy.deepcopy(cfg)
    OmegaConf.set_struct(ecfg, False)
    ecfg.encoder.epochs = encoder_epochs(cfg)
    return ecfg


def encoders(cfg: DictConfig, ds, device: torch.device | str = "cpu", tracker=None) -> dict:
    """``{role: frozen TransitionEncoder}`` of ``cfg`` (``paths.encoder``): loaded when its
    fingerprint matches, else VICReg-trained (``ppgail.train.vicreg``) for
    ``train.encoder_epochs`` (or ``encoder.epochs`` when that is null) and cached."""
    from ppgail.train import vicreg

    validate_config(cfg)  # encoder.epochs / train.encoder_epochs >= 1 before anything is written
    loaded = _load_modules(cfg, "encoder", vicreg.load_encoders, ds, device)
    if loaded is None:
        ecfg = encoder_config(cfg)
        log.info("no encoders at %s: training them with VICReg (%d epochs, thesis §4.2.2)",
                 cfg.paths.encoder, int(ecfg.encoder.epochs))
        loaded = vicreg.train_encoders(ecfg, ds, device=device, tracker=tracker,
                                       fingerprint=expected(cfg, "encoder").to_dict())
    return {r: e.to(device).freeze() for r, e in loaded.items()}


def bc_policies(cfg: DictConfig, ds, device: torch.device | str = "cpu", tracker=None) -> dict:
    """``{role: ModularPolicy}`` behaviour-cloned on ``ds`` (``ppgail.train.bc``, thesis §4.5;
    ``paths.bc``): loaded when its fingerprint matches, else trained and cached, with the bc
    stage's learning curves beside it (``<bc stem>_curves.png``, ``<bc stem>_history.csv``)."""
    from ppgail.train import bc

    validate_config(cfg)
    loaded = _load_modules(cfg, "bc", bc.load_bc, ds, device)
    if loaded is None:
        log.info("no BC policies at %s: training them (thesis §4.5)", cfg.paths.bc)
        loaded = bc.train_bc(cfg, ds, device=device, tracker=tracker,
                             fingerprint=expected(cfg, "bc").to_dict())
        from ppgail.stages.bc import write_curves  # the curves the bc stage draws, here too

        write_curves(cfg, loaded.results)
    else:  # a cached BC: its turn near the target is checked (and warned about) on every load
        bc.turn_check(cfg, loaded, ds)
    return {r: p.to(device) for r, p in loaded.items()}
