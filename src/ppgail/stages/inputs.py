"""Inputs of the learning stages (bc, encoder): the expert dataset, built on first use."""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from omegaconf import DictConfig

log = logging.getLogger(__name__)


def expert_dataset(cfg: DictConfig, device: torch.device | str = "cpu"):
    """``ppgail.data.tensors.load_dataset(cfg.paths.tensors)``; when the file is missing it is
    built first by the tensors stage (which simulates a Couzin expert's tracks if needed)."""
    from ppgail.data.tensors import load_dataset

    path = Path(cfg.paths.tensors)
    if not path.exists():
        log.info("expert dataset %s missing: running the tensors stage first", path)
        from ppgail.stages import tensors as tensors_stage

        tensors_stage.run(cfg)
    return load_dataset(path, device)


def encoders(cfg: DictConfig, ds, device: torch.device | str = "cpu") -> dict:
    """Frozen per-role transition encoders (Algorithm 1 line 2): ``paths.encoder`` when it
    exists, else trained once with VICReg (``ppgail.train.vicreg``, which writes it)."""
    from omegaconf import OmegaConf

    from ppgail.train import vicreg

    path = Path(cfg.paths.encoder)
    if path.exists():
        encs = vicreg.load_encoders(path, ds=ds, device=device)
    else:
        ecfg = cfg
        epochs = cfg.train.get("encoder_epochs")
        if epochs is not None:  # the first-use budget of this job (the encoder stage uses encoder.epochs)
            ecfg = cfg.copy()
            OmegaConf.set_struct(ecfg, False)
            ecfg.encoder.epochs = int(epochs)
        log.info("no encoders at %s: training them with VICReg first (%d epochs)", path, int(ecfg.encoder.epochs))
        encs = vicreg.train_encoders(ecfg, ds, device=device)
    return {r: e.to(device).freeze() for r, e in encs.items()}


def bc_policies(cfg: DictConfig, ds, device: torch.device | str = "cpu") -> dict:
    """BC-pretrained policies ``{role: ModularPolicy}`` (thesis §4.5 ``bc_pretrain``):
    ``paths.bc`` when it exists, else trained with ``ppgail.train.bc`` (which writes it)."""
    from ppgail.train import bc as bc_mod

    path = Path(cfg.paths.bc)
    if path.exists():
        return bc_mod.load_bc(path, ds=ds, device=device)
    return bc_mod.train_bc(cfg, ds, device=device)
