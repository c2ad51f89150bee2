"""Fingerprints of cached artefacts (DESIGN "Artifacts know where they came from").

A fingerprint is a stable hash of exactly the config values an artefact is built from, plus
the fingerprints (or content hashes) of its input files::

    tracks   (simulated Couzin expert)  expert.* (but its file paths), env.*, seed
    tensors  windows.*, env.*, expert.* (but its file paths), seed, input.tracks,
             input.attacks_csv
    encoder  encoder.* (epochs = the epochs this job trains: train.encoder_epochs or
             encoder.epochs), seed, input.tensors
    bc       policy.*, bc.*, seed, input.tensors (with bc.turn_wait or bc.attack_warmup on:
             the turn check's train.long_eval.turn_radius and evaluate.flee_windows too; with
             bc.loss=tobit, train.start_scale)
    detector detector.model_yaml, detector.train.*, seed, input.labels, input.pretrained
             (:func:`detector`, for the detector_train stage)

The default artefact paths are content-addressed through the ``${ppgail.fp:<kind>}``
resolver (``-<digest>``) (``conf/paths/default.yaml``: ``data/tensors/<expert>-<fp>.pt``), so configs that
differ coexist and parallel jobs never overwrite each other's files. The fingerprint is also
stored inside every file; :func:`check` compares it with the job's and names the differing
keys (:class:`FingerprintError`) when a file the user pointed at explicitly was built from
another config.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

RESOLVER = "ppgail.fp"
KINDS = ("tracks", "tensors", "encoder", "bc")
BC_ATTACK_KEYS = ("bc.attack_share", "bc.attack_radius")
BC_WARMUP_KEYS = ("bc.attack_warmup", "bc.attack_warmup_share")
BC_NOISE_KEYS = ("bc.fit_noise", "bc.noise_frames")
BC_TURN_KEYS = ("train.long_eval.turn_radius", "evaluate.flee_windows")  # ppgail.train.bc._turn_settings
# keys of the expert node that are file paths (inputs are hashed by content instead) or only
# weight the loaders (they do not change the tracks)
_EXPERT_PATHS = ("tracks", "attacks_csv")


class FingerprintError(ValueError):
    """A file the user pointed at was built from another config; the message names the keys."""


@dataclass(frozen=True)
class Fingerprint:
    """``items``: flat ``{"windows.length": 10, ..., "input.tracks": "<fp>"}``; ``digest``:
    12 hex characters of their SHA-256."""

    kind: str
    items: dict[str, Any] = field(default_factory=dict)

    @property
    def digest(self) -> str:
        blob = json.dumps(self.items, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:12]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "digest": self.digest, "items": dict(self.items)}


def _flatten(obj: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(obj, Mapping):
        if not obj:
            out[prefix] = {}
        for k in sorted(obj, key=str):
            _flatten(obj[k], f"{prefix}.{k}" if prefix else str(k), out)
    elif isinstance(obj, (list, tuple)):
        out[prefix] = json.loads(json.dumps(list(obj), default=str))
    else:
        out[prefix] = obj


def _node(cfg: DictConfig, key: str) -> Any:
    value = OmegaConf.select(cfg, key, throw_on_missing=False)
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


def for_keys(cfg: DictConfig, kind: str, keys: Sequence[str],
             inputs: Mapping[str, str] | None = None,
             drop: Sequence[str] = ()) -> Fingerprint:
    """The fingerprint of the config nodes ``keys`` (dotted, e.g. ``"detector.train"``), minus
    the flat keys ``drop``, plus ``inputs`` ({name: fingerprint or content hash})."""
    items: dict[str, Any] = {}
    for key in keys:
        _flatten(_node(cfg, key), key, items)
    for k in list(items):
        if any(k == d or k.startswith(d + ".") for d in drop):
            del items[k]
    for name, value in (inputs or {}).items():
        items[f"input.{name}"] = value
    return Fingerprint(kind, items)


_FILE_HASHES: dict[tuple[str, int, int], str] = {}


def file_digest(path: str | os.PathLike | None) -> str:
    """SHA-256 (16 hex) of a file's bytes, ``"missing"`` when it does not exist (cached by
    path, size and mtime, so a resolver may call it often)."""
    if path is None:
        return "none"
    p = Path(path)
    if not p.is_file():
        return "missing"
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _FILE_HASHES:
        h = hashlib.sha256()
        with p.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        _FILE_HASHES[key] = h.hexdigest()[:16]
    return _FILE_HASHES[key]


def dir_digest(path: str | os.PathLike | None) -> str:
    """SHA-256 (16 hex) over the relative paths and :func:`file_digest` of every file under a
    folder (a file: its :func:`file_digest`; ``"missing"`` when absent)."""
    if path is None:
        return "none"
    p = Path(path)
    if p.is_file():
        return file_digest(p)
    if not p.is_dir():
        return "missing"
    h = hashlib.sha256()
    for f in sorted(q for q in p.rglob("*") if q.is_file()):
        h.update(f"{f.relative_to(p).as_posix()}:{file_digest(f)}\n".encode())
    return h.hexdigest()[:16]


def detector(cfg: DictConfig) -> Fingerprint:
    """The fingerprint of YOLO weights trained by ``detector_train``: ``detector.model_yaml``,
    ``detector.train.*`` (but its file paths), ``seed``, the labels (``data.yaml``'s folder) and
    the ``pretrained`` weights, both hashed by content. Store ``detector(cfg).to_dict()`` beside the weights (e.g.
    ``best.json``) and compare with :func:`check` before ``detect`` uses them."""
    data = OmegaConf.select(cfg, "detector.train.data")
    labels = Path(data).parent if data else None
    pre = OmegaConf.select(cfg, "detector.train.pretrained")
    return for_keys(cfg, "detector", ("detector.model_yaml", "detector.train", "seed"),
                    {"labels": dir_digest(labels), "pretrained": file_digest(pre) if pre else "none"},
                    drop=("detector.train.data", "detector.train.project", "detector.train.name",
                          "detector.train.pretrained"))


def simulated(cfg: DictConfig) -> bool:
    """Whether the job's tracks are simulated (a Couzin expert without ``expert.tracks``)
    and so a fingerprinted cache; tracks from video or ``expert.tracks`` are an input."""
    return (str(OmegaConf.select(cfg, "expert.source")) == "couzin"
            and not OmegaConf.select(cfg, "expert.tracks"))


def tracks_file(cfg: DictConfig) -> Path:
    """The tracks table a job reads: ``expert.tracks`` when set (video), else ``paths.tracks``."""
    return Path(OmegaConf.select(cfg, "expert.tracks") or cfg.paths.tracks)


def encoder_epochs(cfg: DictConfig) -> int:
    """VICReg epochs of the encoder this job uses: ``train.encoder_epochs``, else
    ``encoder.epochs`` (the encoder stage sets ``train.encoder_epochs`` to null)."""
    e = OmegaConf.select(cfg, "train.encoder_epochs")
    return int(cfg.encoder.epochs if e is None else e)


def _on(cfg: DictConfig, key: str) -> bool:
    """Whether ``key`` is on for some role (a number or per-role mapping above 0)."""
    w = _node(cfg, key)
    return any(bool(v) for v in (w.values() if isinstance(w, Mapping) else [w]))


def waits(cfg: DictConfig) -> bool:
    """Whether ``bc.turn_wait`` is on for some role (a number or per-role mapping above 0)."""
    return _on(cfg, "bc.turn_wait")


def warms(cfg: DictConfig) -> bool:
    """Whether ``bc.attack_warmup`` is on for some role (it needs ``bc.attack_share``)."""
    return OmegaConf.select(cfg, "bc.attack_share") is not None and _on(cfg, "bc.attack_warmup")


def expected(cfg: DictConfig, kind: str) -> Fingerprint:
    """The fingerprint an artefact ``kind`` (one of :data:`KINDS`) of this config must have."""
    expert_drop = [f"expert.{k}" for k in _EXPERT_PATHS]
    if kind == "tracks":
        return for_keys(cfg, kind, ("expert", "env", "seed"),
                        drop=[*expert_drop, "expert.attack_weight"])
    if kind == "tensors":
        if simulated(cfg):
            tracks = expected(cfg, "tracks").digest
        else:
            tracks = file_digest(tracks_file(cfg))
        attacks = OmegaConf.select(cfg, "expert.attacks_csv")
        inputs = {"tracks": tracks, "attacks_csv": file_digest(attacks) if attacks else "none"}
        return for_keys(cfg, kind, ("windows", "env", "expert", "seed"), inputs, expert_drop)
    if kind == "encoder":
        fp = for_keys(cfg, kind, ("encoder", "seed"),
                      {"tensors": expected(cfg, "tensors").digest})
        fp.items["encoder.epochs"] = encoder_epochs(cfg)
        return fp
    if kind == "bc":
        # bc.attack_share off reproduces the plain BC bit for bit: the lever's keys then stay
        # out, so BC artefacts made before it existed keep their fingerprints
        off = [] if OmegaConf.select(cfg, "bc.attack_share") is not None else list(BC_ATTACK_KEYS)
        if not OmegaConf.select(cfg, "bc.fit_noise", default=False):  # likewise bc.fit_noise
            off += list(BC_NOISE_KEYS)
        if OmegaConf.select(cfg, "bc.loss", default="mse") == "mse":  # and bc.loss
            off.append("bc.loss")
        if not warms(cfg):  # and bc.attack_warmup
            off += list(BC_WARMUP_KEYS)
        if OmegaConf.select(cfg, "policy.squash", default="sigmoid") == "sigmoid":  # policy.squash
            off.append("policy.squash")
        by_role = OmegaConf.select(cfg, "policy.hidden_by_role", default=None) or {}
        if all(v is None for v in by_role.values()):  # and policy.hidden_by_role
            off.append("policy.hidden_by_role")
        keys = ["policy", "bc", "seed"]
        if OmegaConf.select(cfg, "bc.loss", default="mse") == "tobit":  # its fixed noise
            keys.append("train.start_scale")
        if waits(cfg) or warms(cfg):  # the turn check's settings then shape the weights too
            keys += list(BC_TURN_KEYS)
        if not waits(cfg):
            off.append("bc.turn_wait")
        return for_keys(cfg, kind, keys, {"tensors": expected(cfg, "tensors").digest}, off)
    raise ValueError(f"unknown artefact kind {kind!r}; expected one of {KINDS}")


def content_addressed(cfg: DictConfig, kind: str) -> bool:
    """Whether ``kind`` has a fingerprinted cache: every kind but tracks that are not
    simulated (video, ``expert.tracks``: an input, hashed by content)."""
    return kind != "tracks" or simulated(cfg)


def _resolve(kind: str, *, _root_: DictConfig) -> str:
    """``${ppgail.fp:<kind>}``: ``-<digest>`` (empty for a kind without a cache)."""
    kind = str(kind)
    return f"-{expected(_root_, kind).digest}" if content_addressed(_root_, kind) else ""


def register_resolver() -> None:
    """Register ``${ppgail.fp:<kind>}`` (idempotent; ``ppgail.config`` does it on import)."""
    if not OmegaConf.has_resolver(RESOLVER):
        OmegaConf.register_new_resolver(RESOLVER, _resolve, use_cache=False)


def is_explicit(cfg: DictConfig, kind: str) -> bool:
    """Whether ``paths.<kind>`` was set by the user (command line, experiment file) rather
    than the content-addressed default."""
    if not content_addressed(cfg, kind):
        return False
    raw = OmegaConf.to_container(cfg.paths, resolve=False).get(kind)
    return not (isinstance(raw, str) and RESOLVER in raw)


def diff(stored: Mapping[str, Any] | None, fp: Fingerprint) -> list[str]:
    """``["windows.length: file 10, config 6", ...]`` between a stored and an expected
    fingerprint (``stored`` as written by :meth:`Fingerprint.to_dict`)."""
    if not isinstance(stored, Mapping) or "items" not in stored:
        return ["(the file records no fingerprint: it predates fingerprints or was not made "
                "by ppgail)"]
    old = dict(stored["items"])
    out = []
    for k in sorted(set(old) | set(fp.items)):
        a, b = old.get(k, "<absent>"), fp.items.get(k, "<absent>")
        if a != b:
            out.append(f"{k}: file {a!r}, config {b!r}")
    return out or [f"digest: file {stored.get('digest')!r}, config {fp.digest!r}"]


def matches(stored: Mapping[str, Any] | None, fp: Fingerprint) -> bool:
    return isinstance(stored, Mapping) and stored.get("digest") == fp.digest


def check(path: str | os.PathLike, stored: Mapping[str, Any] | None, fp: Fingerprint,
          key: str) -> None:
    """Raise :class:`FingerprintError` naming ``path``, the config key ``key`` that points at
    it and every differing config key, unless ``stored`` matches ``fp``."""
    if matches(stored, fp):
        return
    keys = diff(stored, fp)
    raise FingerprintError(
        f"{path} ({key}) was built from another config: {'; '.join(keys)}. Rebuild it with "
        f"its stage, point {key} at a matching file, or drop the {key} override to use the "
        "content-addressed cache"
    )
