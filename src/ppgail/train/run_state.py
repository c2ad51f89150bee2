"""Run state of a GAIL job: the run folder, ``last.pt`` (everything needed to resume with no
lost or repeated generation), ``best.pt`` (the policies that were scored) and ``summary.json``.

* ``last.pt`` holds the trainer (policies, EMAs, critics, optimisers, ES states, generators),
  the evaluator (MMD bandwidth, bands), the in-run evaluation history, the best selection and
  the metrics not yet flushed to the tracker. Metrics are flushed right after the checkpoint
  is written, so a killed run resumed with ``resume=true`` logs every generation exactly once.
* ``best.pt`` holds the rollout policies of the *start* of the selected generation — the
  weights that collected the windows the selection scored — with the generators of that
  moment, so re-scoring ``best.pt`` reproduces the logged value (:func:`rescore`).
"""

from __future__ import annotations

import hashlib
import json
import random
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from ppgail.config import to_container
from ppgail.train import es as es_mod

# config keys that do not change what a run computes (and paths: the same folder spelled
# differently must find the same run)
_NOT_RUN = ("resume", "threads", "device", "tracker", "paths", "evaluate", "run_id", "checkpoint",
            "run_name", "sweep")


class ResumeError(FileNotFoundError):
    """``resume=true`` found no checkpoint for this run."""


def run_key(cfg: DictConfig) -> str:
    """Stable name of this run's folder: ``run_name``, or the expert plus a hash of the config
    without the keys that do not change the result (:data:`_NOT_RUN`, ``train.run_dir``)."""
    if cfg.get("run_name"):
        return str(cfg.run_name)
    c = to_container(cfg)
    root = str(cfg.paths.root)
    for k in _NOT_RUN:
        c.pop(k, None)
    c.get("train", {}).pop("run_dir", None)
    c.get("train", {}).pop("snapshot_every", None)  # what is kept, not what is computed
    c = _unrooted(c, root)
    h = hashlib.sha1(json.dumps(c, sort_keys=True, default=str).encode()).hexdigest()[:10]
    return f"{cfg.expert.name}-{h}"


def _unrooted(obj, root: str):
    """``obj`` with the project root removed from every path string (the same root spelled
    ``/x`` or ``/x/../x`` gives the same run folder)."""
    if isinstance(obj, dict):
        return {k: _unrooted(v, root) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unrooted(v, root) for v in obj]
    if isinstance(obj, str) and root and root in obj:
        return obj.replace(root, "<root>")
    return obj


def run_dir(cfg: DictConfig) -> Path:
    if cfg.train.get("run_dir"):
        return Path(cfg.train.run_dir)
    return Path(cfg.paths.gail) / run_key(cfg)


@dataclass
class RunState:
    """What the job keeps beside the trainer: best selection, history, unflushed metrics."""

    run_id: str | None = None
    best: dict = field(default_factory=lambda: {"score": float("inf"), "generation": None, "values": {}})
    history: list = field(default_factory=list)      # [(generation, {eval/...: value})]
    pending: list = field(default_factory=list)      # [(generation, metrics)] not yet logged
    last: dict = field(default_factory=dict)         # latest value of every metric


def trainer_state(trainer, evaluator, rs: RunState) -> dict:
    return {
        "generation": trainer.generation,
        "run_id": rs.run_id,
        "policies": {r: p.state_dict() for r, p in trainer.policies.items()},
        "emas": {r: e.state_dict() for r, e in trainer.emas.items()},
        "critics": {k: c.state_dict() for k, c in trainer.critics.items()},
        "optims": {k: o.state_dict() for k, o in trainer.optims.items()},
        "es": {k: s.state_dict() for k, s in trainer.es.items()},
        "rng": {
            "g_cpu": trainer.g_cpu.get_state(),
            "g_dev": trainer.g_dev.get_state(),
            # library code draws only from named generators; the global states are kept so
            # that third-party code that does not still resumes exactly
            "torch": torch.get_rng_state(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            "python": random.getstate(),
            "numpy": np.random.get_state(),
        },
        "updater": None if trainer.updater is None else trainer.updater.state_dict(),
        "school": None if trainer.school is None else trainer.school.state_dict(),
        "evaluator": evaluator.state_dict(),
        "frozen": dict(trainer.frozen),
        "freeze_streak": dict(trainer.freeze_streak),
        "best": rs.best,
        "history": rs.history,
        "pending": rs.pending,
        "last": rs.last,
    }


def load_trainer_state(trainer, evaluator, s: dict, where: Path) -> RunState:
    """Restore ``s`` (from :func:`trainer_state`) into ``trainer``/``evaluator``; a checkpoint
    of another set of roles is refused naming both."""
    have, want = sorted(s.get("policies", {})), sorted(trainer.policies)
    if have != want:
        raise ResumeError(
            f"{where}: checkpoint has policies for roles {have} but this run's expert has {want}; "
            "point train.run_dir at a run of this expert, or start fresh with resume=false"
        )
    trainer.generation = int(s["generation"])
    for r, p in trainer.policies.items():
        p.load_state_dict(s["policies"][r])
    for r, e in trainer.emas.items():
        if r in s["emas"]:
            st = s["emas"][r]
            if bool(st.get("initted", False)) and getattr(e, "ema_model", None) is None:
                e.init_ema()
            e.load_state_dict(st, strict=False)
    for k, c in trainer.critics.items():
        c.load_state_dict(s["critics"][k])
    for k, o in trainer.optims.items():
        o.load_state_dict(s["optims"][k])
    trainer.es = {k: es_mod.ESState.from_state_dict(v, trainer.device) for k, v in s["es"].items()}
    if trainer.school is not None:
        if s.get("school") is None:
            raise ResumeError(f"{where}: checkpoint of a run without critic.school; this run has one "
                              "(critic.school.weight > 0): start fresh with resume=false or set the weight to 0")
        trainer.school.load_state_dict(s["school"])
    rng = s["rng"]
    trainer.g_cpu.set_state(rng["g_cpu"])
    trainer.g_dev.set_state(rng["g_dev"])
    torch.set_rng_state(rng["torch"])
    if rng.get("cuda") is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(rng["cuda"])
    random.setstate(rng["python"])
    np.random.set_state(rng["numpy"])
    if trainer.updater is not None:
        if s.get("updater") is None:
            raise ResumeError(f"{where}: checkpoint of an ES run, but this run uses "
                              f"trainer={trainer.trainer_name}; resume it with the trainer it was started with")
        trainer.updater.load_state_dict(s["updater"])
    elif s.get("updater") is not None:
        raise ResumeError(f"{where}: checkpoint of a gradient-trainer run, but this run uses trainer=es")
    evaluator.load_state_dict(s.get("evaluator", {}))
    trainer.frozen = dict(s.get("frozen", {}))
    trainer.freeze_streak = dict(s.get("freeze_streak", {}))
    trainer.apply_frozen()
    return RunState(s.get("run_id"), s["best"], list(s.get("history", [])),
                    list(s.get("pending", [])), dict(s.get("last", {})))


def save(path: Path, state: dict, cfg: DictConfig, meta: dict) -> Path:
    from ppgail.models.checkpoint import save_checkpoint

    return save_checkpoint(path, state, to_container(cfg), meta)


def load(path: Path) -> dict:
    from ppgail.models.checkpoint import load_checkpoint

    return load_checkpoint(path, None)


def _save_policies(path: Path, trainer, policies: dict, generation: int, kind: str,
                   cfg: DictConfig, **extra) -> Path:
    """A policies payload (``best.pt``, a snapshot): the weights, their constructors'
    arguments and ``extra``, with the dataset's layout in the metadata."""
    from ppgail.models.checkpoint import dataset_meta

    state = {"generation": generation, "policies": policies,
             "policy_kwargs": {r: p.init_kwargs() for r, p in trainer.policies.items()}, **extra}
    meta = {"kind": kind, "generation": generation, **dataset_meta(trainer.ds)}
    return save(path, state, cfg, meta)


def save_best(path: Path, trainer, snap: dict, generation: int, values: dict, cfg: DictConfig) -> Path:
    """``best.pt``: the snapshot taken at the start of the selected generation."""
    return _save_policies(path, trainer, snap["policies"], generation, "gail_best", cfg,
                          values=values, rng={"g_cpu": snap["g_cpu"], "g_dev": snap["g_dev"]})


SNAPSHOTS = "snapshots"  # folder of a run dir holding the train.snapshot_every policy snapshots


def save_snapshot(rdir: Path, trainer, cfg: DictConfig) -> Path:
    """``snapshots/g<generation>.pt``: the rollout policies after ``trainer.generation``
    generations (what ``last.pt`` would give the evaluate stage at that moment), so that the
    evaluate stage can judge the last 20 % of training on held-out starts
    (``ppgail.analysis.goal``). A policies-only payload in ``best.pt``'s format."""
    gen = int(trainer.generation)
    return _save_policies(Path(rdir) / SNAPSHOTS / f"g{gen:06d}.pt", trainer, trainer.snapshot(),
                          gen, "gail_snapshot", cfg)


def snapshot_paths(rdir: Path) -> dict[int, Path]:
    """``{generation: path}`` of the snapshots in a run dir (empty when there are none)."""
    d = Path(rdir) / SNAPSHOTS
    out = {}
    for p in sorted(d.glob("g*.pt")) if d.is_dir() else ():
        if p.stem[1:].isdigit():
            out[int(p.stem[1:])] = p
    return out


def policies_from(trainer, state: dict) -> dict:
    """Copies of the trainer's policies holding ``state["policies"]`` (a best/last payload)."""
    import copy

    out = {}
    for r, p in trainer.policies.items():
        q = copy.deepcopy(p)
        q.load_state_dict(state["policies"][r])
        out[r] = q
    return out


def rescore(trainer, evaluator, best_state: dict) -> dict:
    """Re-run the selected generation's collection and evaluation from ``best.pt``: the same
    policies from the same generator states give the logged ``eval/*`` values."""
    from ppgail.seeding import generator

    g_cpu = torch.Generator().set_state(best_state["rng"]["g_cpu"])
    g_dev = torch.Generator(device=trainer.device).set_state(best_state["rng"]["g_dev"])
    policies = policies_from(trainer, best_state)
    col = trainer.collect_policy(policies, g_cpu=g_cpu, g_dev=g_dev)
    gen = int(best_state["generation"])
    out = evaluator.evaluate(col, generator(int(trainer.cfg.seed), f"eval/gen{gen}"))
    if any(k.startswith("long/") for k in best_state.get("values", {})):
        out.update(evaluator.long.evaluate(policies))
    return out


@dataclass
class Summary:
    """What a run ends with (also written as ``summary.json``)."""

    run_dir: str
    run_id: str | None
    generations: int
    best_generation: int | None = None
    final: dict = field(default_factory=dict)        # final/<source>/<role>/<metric>_*
    baseline: dict = field(default_factory=dict)     # {split: {role: {metric: {mean, std, upper}}}}
    in_band: dict = field(default_factory=dict)      # {role: bool} held-out mean of best.pt in band

    def to_dict(self) -> dict:
        return dict(self.__dict__)
