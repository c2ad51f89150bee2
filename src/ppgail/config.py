"""Small helpers shared by every job: config composition, threads, device, seeds.

``compose`` is what tests (and notebooks) use instead of ``@hydra.main``: it returns the
same config a command line would, with ``HydraConfig`` set so ``hydra.runtime.choices`` works.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def compose(
    overrides: Sequence[str] = (),
    root: str | Path | None = None,
    config_name: str = "train",
) -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with ``overrides``, as the command line would.

    ``root`` points ``paths.root`` (hence data/, outputs/, the MLflow store) at another
    folder, e.g. a test's ``tmp_path``.
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    overrides = list(overrides)
    if root is not None:
        overrides.append(f"paths.root={Path(root).as_posix()}")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = hydra_compose(config_name, overrides=overrides, return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)
    return cfg


def active_stabilisers(cfg: DictConfig) -> list[str]:
    """Names of the selected stabilisers (``hydra.runtime.choices`` does not record lists)."""
    node = cfg.get("stabiliser") or {}
    return sorted(node.keys())


def setup_job(cfg: DictConfig) -> torch.device:
    """Set threads and seeds deliberately; return the torch device (``device=cuda`` checked)."""
    torch.set_num_threads(int(cfg.threads))
    seed = int(cfg.seed)
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return resolve_device(cfg.device)


def resolve_device(name: str) -> torch.device:
    """``cpu`` or ``cuda[:i]``; a clear error when CUDA is asked for but absent."""
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("device=cuda was requested but torch sees no CUDA device; use device=cpu")
    return dev


def to_container(cfg: DictConfig) -> dict:
    """The resolved config as plain Python (without the ``hydra`` node)."""
    c = OmegaConf.to_container(cfg, resolve=True)
    c.pop("hydra", None)
    return c
