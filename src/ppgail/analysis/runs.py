"""Which checkpoint an evaluation reads, and the config it is evaluated under.

* ``checkpoint=``: a GAIL checkpoint file, or a GAIL run directory (``evaluate.which``:
  ``best.pt`` or ``last.pt``);
* ``run_id=``: the GAIL run's directory from its MLflow ``run_dir`` tag; when that is not on
  this machine the run's ``checkpoints/best.pt`` artifact is downloaded;
* neither: the most recent GAIL run directory of the expert under ``paths.gail`` that holds
  a ``summary.json`` (a finished run).
"""

from __future__ import annotations

import json
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

ROLE_NODES = ("env", "expert", "policy", "windows", "encoder", "train")


class EvaluateError(RuntimeError):
    """No checkpoint to evaluate, or one that cannot be used; the message says what to pass."""


def ckpt_in_dir(d: Path, which: str) -> Path:
    order = [f"{which}.pt"] + [f for f in ("best.pt", "last.pt") if f != f"{which}.pt"]
    for name in order:
        if (d / name).exists():
            return d / name
    raise EvaluateError(f"{d}: no GAIL checkpoint ({' or '.join(order)}) in this run directory")


def summary_run_id(d: Path) -> str | None:
    s = d / "summary.json"
    if s.exists():
        try:
            return json.loads(s.read_text()).get("run_id")
        except (OSError, json.JSONDecodeError):
            return None
    return None


def latest_gail_run(gail_dir: Path) -> Path:
    """The most recently finished GAIL run directory (one with ``summary.json``)."""
    done = sorted(Path(gail_dir).glob("*/summary.json"), key=lambda p: p.stat().st_mtime)
    if not done:
        raise EvaluateError(
            f"no finished GAIL run under {gail_dir} (no */summary.json); train one with "
            "`python train.py expert=...`, or pass run_id=<MLflow run id> or checkpoint=<path>"
        )
    return done[-1].parent


def run_dir_of(cfg: DictConfig, run_id: str) -> Path | None:
    """The ``run_dir`` tag of an MLflow run (None without MLflow or the tag)."""
    if not str(cfg.tracker.get("_target_", "")).endswith("MlflowTracker"):
        return None
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=str(cfg.tracker.uri))
    try:
        run = client.get_run(run_id)
    except Exception as e:  # noqa: BLE001 - any lookup failure: say which id
        raise EvaluateError(f"run_id={run_id}: no such MLflow run in {cfg.tracker.uri} ({e})") from e
    d = run.data.tags.get("run_dir")
    if d and Path(d).exists():
        return Path(d)
    dst = Path(cfg.paths.evaluate) / "downloaded" / run_id
    dst.mkdir(parents=True, exist_ok=True)
    try:
        client.download_artifacts(run_id, "checkpoints/best.pt", str(dst))
    except Exception as e:  # noqa: BLE001
        raise EvaluateError(
            f"run_id={run_id}: its run_dir {d!r} is not on this machine and the run has no "
            f"checkpoints/best.pt artifact ({e})"
        ) from e
    return dst / "checkpoints"


def locate(cfg: DictConfig) -> tuple[Path, str | None]:
    """``(checkpoint file, MLflow run id or None)`` per the module docstring."""
    which = str(cfg.evaluate.which)
    if which not in ("best", "last"):
        raise EvaluateError(f"evaluate.which must be best or last, got {which!r}")
    run_id = cfg.get("run_id")
    if cfg.get("checkpoint"):
        p = Path(str(cfg.checkpoint))
        if not p.exists():
            raise EvaluateError(f"checkpoint={p}: no such file or directory")
        path = ckpt_in_dir(p, which) if p.is_dir() else p
        return path, run_id or summary_run_id(path.parent)
    if run_id:
        d = run_dir_of(cfg, str(run_id))
        if d is None:
            raise EvaluateError(
                f"run_id={run_id} needs tracker=mlflow to find the run; pass checkpoint=<path>"
            )
        return ckpt_in_dir(d, which), str(run_id)
    d = latest_gail_run(Path(cfg.paths.gail))
    return ckpt_in_dir(d, which), summary_run_id(d)


def labelled_outputs(specs, name: str) -> dict[str, Path]:
    """``{label: DIR/name}`` of command-line ``LABEL=DIR`` arguments, one evaluate output
    directory per run (the cross-seed scripts); :class:`EvaluateError` names a bad argument
    or a missing file."""
    out = {}
    for spec in specs:
        label, sep, d = str(spec).partition("=")
        if not sep:
            raise EvaluateError(f"{spec!r}: expected LABEL=DIR")
        path = Path(d) / name
        if not path.is_file():
            raise EvaluateError(f"{label}: no {path} (run the evaluate stage's long_horizon "
                                "section there)")
        out[label] = path
    return out


def sibling(ckpt: Path, name: str) -> Path | None:
    """``best.pt`` / ``last.pt`` beside ``ckpt`` (the other checkpoint of the same run); for a
    snapshot (``<run>/snapshots/g*.pt``), the run's own."""
    d = Path(ckpt).parent
    p = (d.parent if d.name == "snapshots" else d) / name
    return p if p.exists() else None


def eval_config(cfg: DictConfig, ckpt_config: dict) -> DictConfig:
    """The command line's config with the checkpoint's env/expert/policy/windows/encoder/train."""
    over = {k: ckpt_config[k] for k in ROLE_NODES if isinstance(ckpt_config.get(k), dict)}
    out = cfg.copy()
    OmegaConf.set_struct(out, False)
    for k, v in over.items():
        out[k] = v  # whole nodes: the checkpoint's expert may have other keys than ours
    return out


def couzin_model(cfg: DictConfig, ds, device):
    """The Couzin model: the expert's own Couzin settings, else ``evaluate.couzin``."""
    from ppgail.sim.couzin import CouzinModel

    node = {
        "n_prey": int(ds.n_prey),
        "n_predators": int(ds.n_predators),
        "couzin": OmegaConf.to_container(cfg.expert.couzin if cfg.expert.get("couzin")
                                         else cfg.evaluate.couzin, resolve=True),
        "predator": None,
    }
    if ds.n_predators:
        pred = cfg.expert.get("predator") or cfg.evaluate.predator
        node["predator"] = OmegaConf.to_container(pred, resolve=True)
    return CouzinModel.from_cfg(OmegaConf.create(node), cfg.env, device=device)
