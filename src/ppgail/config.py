"""Small helpers shared by every job: config composition, threads, device, seeds.

``compose`` is what tests (and notebooks) use instead of ``@hydra.main``: it returns the
same config a command line would, with ``HydraConfig`` set so ``hydra.runtime.choices`` works.
"""

from __future__ import annotations

import contextlib
import contextvars
import random
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from ppgail.data.fingerprint import register_resolver

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
register_resolver()  # ${ppgail.fp:<kind>} in conf/paths/default.yaml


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


def _int(v) -> int:
    """``v`` as an int; a bool, a fractional number or a non-numeric string raise ValueError."""
    if isinstance(v, bool):
        raise ValueError("a bool is not an integer")
    if isinstance(v, float) and not v.is_integer():
        raise ValueError(f"{v} is not an integer")
    return int(v)


def per_role(value, role: str, default):
    """A setting given once for every role, or per role as ``{predator: a, prey: b}`` (a role
    the mapping does not name gets ``default``): ``bc.max_epochs``, ``train.bc_weight``,
    ``trainer.bc_weight``, ``critic.input``."""
    if isinstance(value, Mapping):
        return value.get(role, default)
    return value


def role_weights(value, roles, key: str) -> dict[str, float]:
    """``{role: weight}`` of a loss weight given once or per role (``train.bc_weight``,
    ``trainer.bc_weight``); a role the mapping does not name gets 0. Raises ValueError naming
    ``key`` on a negative weight or an unknown role."""
    if not per_role_ok(value if value is not None else 0.0, lambda e: float(e) >= 0):
        raise ValueError(f"{key} = {value!r}: expected a number >= 0, or one per role "
                         "({predator: a, prey: b})")
    return {r: float(per_role(value, r, 0.0) or 0.0) for r in roles}


def _widths(v) -> bool:
    """Whether ``v`` is a non-empty list of layer widths >= 1 (``policy.hidden``)."""
    return (isinstance(v, Sequence) and not isinstance(v, str) and len(v) > 0
            and all(_int(e) >= 1 for e in v))


def per_role_ok(v, ok) -> bool:
    """``ok`` holds for ``v``, or for every value of a per-role mapping naming only roles."""
    if isinstance(v, Mapping):
        return set(v) <= {"predator", "prey"} and all(ok(e) for e in v.values())
    return ok(v)


def _check(cfg: DictConfig, key: str, ok, expected: str, allow_null: bool = True) -> None:
    value = OmegaConf.select(cfg, key, throw_on_missing=False)
    if value is None and allow_null:
        return
    try:
        good = bool(ok(value))
    except (TypeError, ValueError, OverflowError):  # int("two"), float("abc"), int(None)
        good = False
    if not good:
        raise ConfigError(f"config field {key} = {value!r}: expected {expected}")


def validate_config(cfg: DictConfig) -> None:
    """Fail early, naming the field, on values no job can run with (before anything is
    written)."""
    pos = "a number > 0"
    pos_int = "an integer >= 1"
    _check(cfg, "seed", lambda v: _int(v) >= 0, "an integer >= 0", allow_null=False)
    _check(cfg, "threads", lambda v: _int(v) >= 1, pos_int)
    for key in ("width", "height", "prey_speed", "pred_speed", "step_size", "max_turn",
                "max_speed"):
        _check(cfg, f"env.{key}", lambda v: float(v) > 0, pos)
    _check(cfg, "env.boundary", lambda v: v in ("reflect", "periodic", "none"),
           "one of reflect, periodic, none")
    _check(cfg, "expert.n_predators", lambda v: _int(v) in (0, 1), "0 or 1")
    try:
        n_pred = _int(OmegaConf.select(cfg, "expert.n_predators") or 0)
    except ValueError:
        n_pred = 0
    _check(cfg, "expert.n_prey", lambda v: _int(v) >= (1 if n_pred else 2),
           "at least 1 prey with a predator, 2 without")
    _check(cfg, "windows.length", lambda v: _int(v) >= 2, "an integer >= 2 (one transition)")
    _check(cfg, "windows.stride", lambda v: _int(v) >= 1, pos_int)
    _check(cfg, "windows.min_present", lambda v: 0 < float(v) <= 1, "a fraction in (0, 1]")
    for key in ("num_generations", "performance_eval", "checkpoint_every", "pert_steps",
                "episodes"):
        _check(cfg, f"train.{key}", lambda v: _int(v) >= 1, pos_int)
    _check(cfg, "train.encoder_epochs", lambda v: _int(v) >= 1,
           "an integer >= 1 (VICReg epochs of the encoder a GAIL job trains on first use), or "
           "null for encoder.epochs")
    for key in ("train.time_budget_s", "train.deadline_s"):
        _check(cfg, key, lambda v: float(v) >= 0, "null or seconds >= 0")
    _check(cfg, "es.num_perturbations", lambda v: _int(v) >= 1, pos_int)
    _check(cfg, "encoder.epochs", lambda v: _int(v) >= 1,
           "an integer >= 1 (an untrained encoder is never cached)")
    _check(cfg, "encoder.batch_size", lambda v: _int(v) >= 2,
           "an integer >= 2 (VICReg needs two windows per batch)")
    _check(cfg, "bc.batch_size", lambda v: _int(v) >= 1, pos_int)
    _check(cfg, "bc.max_epochs", lambda v: per_role_ok(v, lambda e: _int(e) >= 1),
           "an integer >= 1, or one per role ({predator: N, prey: M})")
    for key in ("train.bc_weight", "trainer.bc_weight"):
        _check(cfg, key, lambda v: per_role_ok(v, lambda e: float(e) >= 0),
               "a number >= 0, or one per role ({predator: a, prey: b})")
    _check(cfg, "train.start_scale",
           lambda v: isinstance(v, Mapping) and all(e is None or float(e) > 0 for e in v.values()),
           "null, or a positive pre-squash noise scale per role, e.g. {predator: 0.5}")
    _check(cfg, "policy.hidden", _widths, "a non-empty list of integers >= 1, e.g. [64, 32, 16]",
           allow_null=False)
    _check(cfg, "policy.hidden_by_role",
           lambda v: per_role_ok(v, lambda e: e is None or _widths(e)) and isinstance(v, Mapping),
           "null per role, or the role's hidden widths, e.g. {prey: [128, 64, 32]}")
    _check(cfg, "bc.patience", lambda v: _int(v) >= 1, pos_int)
    _check(cfg, "bc.turn_wait", lambda v: per_role_ok(v, lambda e: e is None or _int(e) >= 0),
           "an integer >= 0 (epochs), or one per role ({prey: N})")
    _check(cfg, "bc.fit_noise", lambda v: isinstance(v, bool), "true or false")
    _check(cfg, "bc.loss", lambda v: v in ("mse", "nll", "tobit"),
           "mse (the thesis: the deterministic action's squared error), nll (the policy's "
           "censored log-likelihood) or tobit (the same with the noise fixed at "
           "train.start_scale; ppgail.train.bc.frame_loss)")
    _check(cfg, "bc.noise_frames", lambda v: _int(v) >= 1, pos_int)
    for key in ("encoder.lr", "bc.lr"):
        _check(cfg, key, lambda v: float(v) > 0, pos)
    _check(cfg, "video.overlay.scale", lambda v: float(v) > 0,
           "a number > 0 (the overlay video's size relative to the input frames)")
    _check(cfg, "evaluate.map_grid", lambda v: _int(v) >= 2,
           "an integer >= 2 (grid points per axis of the policy maps)")


_NESTED: contextvars.ContextVar[bool] = contextvars.ContextVar("ppgail_nested_job",
                                                              default=False)


@contextlib.contextmanager
def nested_job() -> Iterator[None]:
    """Inside it, :func:`setup_job` of a stage that an entry point runs for its inputs
    validates only: it does not reset threads or reseed the global RNGs of the job."""
    token = _NESTED.set(True)
    try:
        yield
    finally:
        _NESTED.reset(token)


def setup_job(cfg: DictConfig) -> torch.device:
    """Validate the config; at the entry point of a job (not inside :func:`nested_job`) set
    the threads and seed the global RNGs once; return the torch device.

    Library code draws from named generators (``ppgail.seeding.generator``); the global seed
    only fixes what third-party code draws (e.g. default ``nn.Module`` initialisation)."""
    validate_config(cfg)
    if not _NESTED.get():
        torch.set_num_threads(int(cfg.threads))
        seed = int(cfg.seed)
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)
    return resolve_device(cfg.device)


def resolve_device(name: str) -> torch.device:
    """``cpu`` or ``cuda[:i]``; a clear error when CUDA is asked for but absent."""
    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError) as e:
        raise ConfigError(f"config field device = {name!r}: expected cpu or cuda[:i] ({e})") from e
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError("config field device = 'cuda' was requested but torch sees no CUDA "
                          "device; use device=cpu")
    return dev


def to_container(cfg: DictConfig) -> dict:
    """The resolved config as plain Python (without the ``hydra`` node)."""
    return {
        k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k]) else cfg[k]
        for k in cfg.keys()
        if k != "hydra"
    }
