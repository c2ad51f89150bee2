"""The expert dataset's container and file format (built by :mod:`ppgail.data.tensors`).

:class:`ExpertDataset` holds per role ``x [B, T, A_r, N_r, F_r + 1]`` (action last), the
masks, the arena states of every window frame, the split, the sampling weights, the scaling
and ``meta`` (the build report, the tracks metadata and the fingerprint,
``ppgail.data.fingerprint``); :func:`save_dataset` / :func:`load_dataset` store it as one
``torch.save`` file of plain tensors and dicts (``weights_only`` loading).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from ppgail.data.checks import DatasetError
from ppgail.data.schema import atomic_path

FORMAT = "ppgail.expert_dataset"
VERSION = 1
ROLES = ("predator", "prey")


@dataclass
class RoleTensors:
    """One role's windows: ``x [B, T, A_r, N_r, F_r + 1]`` (action last), ``mask``,
    ``agent_mask``, ``channels``."""

    x: torch.Tensor
    mask: torch.Tensor
    agent_mask: torch.Tensor
    channels: tuple[str, ...]

    @property
    def state(self) -> torch.Tensor:
        """The state channels ``x[..., :-1]`` (what policies and encoders consume)."""
        return self.x[..., :-1]

    def to(self, device) -> RoleTensors:
        return RoleTensors(self.x.to(device), self.mask.to(device), self.agent_mask.to(device),
                           self.channels)


@dataclass
class ExpertDataset:
    """The expert dataset artifact (module docstring). ``to`` returns a moved copy."""

    roles: dict[str, RoleTensors]
    pos: torch.Tensor
    vel: torch.Tensor
    heading: torch.Tensor
    present: torch.Tensor
    split: dict[str, torch.Tensor]
    weight: torch.Tensor
    attack: torch.Tensor
    n_prey: int
    n_predators: int
    scaling: dict[str, float]
    meta: dict[str, Any]
    recording: torch.Tensor  # [B] index into meta["recordings"]
    start_frame: torch.Tensor  # [B] table frame of window frame 0
    track_ids: torch.Tensor  # [B, A] track id of each agent (-1 = padding)
    action: torch.Tensor  # [B, T, A] action of every agent in [0, 1] (0 where absent)

    @property
    def n_windows(self) -> int:
        return int(self.pos.shape[0])

    @property
    def length(self) -> int:
        return int(self.pos.shape[1])

    @property
    def n_agents(self) -> int:
        return int(self.pos.shape[2])

    @property
    def device(self) -> torch.device:
        return self.pos.device

    def __len__(self) -> int:
        return self.n_windows

    def sample(self, split: str, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` window indices of ``split`` drawn with replacement, weighted by ``weight``
        (attack windows oversampled by ``expert.attack_weight``)."""
        if split not in self.split:
            raise KeyError(f"unknown split {split!r}; the dataset has {sorted(self.split)}")
        idx = self.split[split]
        if idx.numel() == 0:
            raise DatasetError(f"split {split!r} has no windows (see the tensors stage report)")
        dev = generator.device if generator is not None else idx.device
        w = self.weight[idx].to(dev)
        pick = torch.multinomial(w, int(n), replacement=True, generator=generator)
        return idx.to(dev)[pick].to(idx.device)

    def to(self, device) -> ExpertDataset:
        device = torch.device(device)
        mv = {k: getattr(self, k).to(device) for k in
              ("pos", "vel", "heading", "present", "weight", "attack", "recording",
               "start_frame", "track_ids", "action")}
        return ExpertDataset(
            roles={r: t.to(device) for r, t in self.roles.items()},
            split={k: v.to(device) for k, v in self.split.items()},
            n_prey=self.n_prey, n_predators=self.n_predators, scaling=dict(self.scaling),
            meta=self.meta, **mv,
        )

    def state(self, idx: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Arena state tensors of windows ``idx`` (all when None): pos, heading, present."""
        sel = slice(None) if idx is None else idx
        return {"pos": self.pos[sel], "heading": self.heading[sel], "present": self.present[sel]}


def _plain(obj):
    """JSON round trip: only plain Python types in ``meta`` (torch.load weights_only)."""
    return json.loads(json.dumps(obj, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


def save_dataset(ds: ExpertDataset, path: str | os.PathLike) -> Path:
    """Write ``ds`` atomically as one ``torch.save`` file of plain tensors and dicts."""
    path = Path(path)
    ds = ds.to("cpu")
    blob = {
        "format": FORMAT,
        "version": VERSION,
        "roles": {r: {"x": t.x, "mask": t.mask, "agent_mask": t.agent_mask,
                      "channels": list(t.channels)} for r, t in ds.roles.items()},
        **{k: getattr(ds, k) for k in ("pos", "vel", "heading", "present", "weight", "attack",
                                       "recording", "start_frame", "track_ids", "action")},
        "split": dict(ds.split),
        "n_prey": int(ds.n_prey),
        "n_predators": int(ds.n_predators),
        "scaling": {k: float(v) for k, v in ds.scaling.items()},
        "meta": _plain(ds.meta),
    }
    with atomic_path(path) as tmp:
        torch.save(blob, tmp)
    return path


def load_dataset(path: str | os.PathLike, device="cpu") -> ExpertDataset:
    """Load a dataset written by :func:`save_dataset` onto ``device``."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such expert dataset; build it with "
                           "`python -m ppgail.stages.tensors expert=...`")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means "not a dataset"
        raise DatasetError(f"{path}: not a readable expert dataset ({e})") from e
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise DatasetError(f"{path}: not a ppgail expert dataset (format {FORMAT!r} expected)")
    if blob.get("version") != VERSION:
        raise DatasetError(f"{path}: dataset version {blob.get('version')} but this code reads "
                           f"version {VERSION}; rebuild it with the tensors stage")
    roles = {r: RoleTensors(d["x"], d["mask"], d["agent_mask"], tuple(d["channels"]))
             for r, d in blob["roles"].items()}
    ds = ExpertDataset(
        roles=roles,
        **{k: blob[k] for k in ("pos", "vel", "heading", "present", "weight", "attack",
                                "recording", "start_frame", "track_ids", "action")},
        split=dict(blob["split"]), n_prey=int(blob["n_prey"]),
        n_predators=int(blob["n_predators"]), scaling=dict(blob["scaling"]), meta=blob["meta"],
    )
    return ds.to(device)
