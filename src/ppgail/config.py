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


class ConfigError(ValueError):
    """An impossible config value; the message names the field and what was expected."""


def _check(cfg: DictConfig, key: str, ok, expected: str) -> None:
    value = OmegaConf.select(cfg, key)
    if value is None:
        return
    try:
        good = ok(value)
    except TypeError:
        good = False
    if not good:
        raise ConfigError(f"config field {key} = {value!r}: expected {expected}")


def validate_config(cfg: DictConfig) -> None:
    """Fail early, naming the field, on values no job can run with."""
    pos = "a number > 0"
    for key in ("width", "height", "prey_speed", "pred_speed", "step_size", "max_turn",
                "max_speed"):
        _check(cfg, f"env.{key}", lambda v: float(v) > 0, pos)
    _check(cfg, "env.boundary", lambda v: v in ("reflect", "periodic", "none"),
           "one of reflect, periodic, none")
    _check(cfg, "expert.n_predators", lambda v: int(v) in (0, 1), "0 or 1")
    n_pred = int(OmegaConf.select(cfg, "expert.n_predators") or 0)
    _check(cfg, "expert.n_prey", lambda v: int(v) >= (1 if n_pred else 2),
           "at least 1 prey with a predator, 2 without")
    _check(cfg, "windows.length", lambda v: int(v) >= 2, "an integer >= 2 (one transition)")
    _check(cfg, "windows.min_present", lambda v: 0 < float(v) <= 1, "a fraction in (0, 1]")
    for key in ("num_generations", "performance_eval", "checkpoint_every", "pert_steps",
                "episodes"):
        _check(cfg, f"train.{key}", lambda v: int(v) >= 1, "an integer >= 1")
    _check(cfg, "es.num_perturbations", lambda v: int(v) >= 1, "an integer >= 1")
    _check(cfg, "threads", lambda v: int(v) >= 1, "an integer >= 1")


def setup_job(cfg: DictConfig) -> torch.device:
    """Validate the config, set threads and seeds deliberately; return the torch device."""
    validate_config(cfg)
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
    return {
        k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k]) else cfg[k]
        for k in cfg.keys()
        if k != "hydra"
    }
