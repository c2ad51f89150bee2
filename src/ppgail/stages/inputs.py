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
