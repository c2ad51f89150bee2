"""Checkpoints of trained artifacts (policies, encoders, critics, GAIL state).

One ``torch.save`` file (written atomically) holding::

    {"format": "ppgail.checkpoint", "version": 1,
     "state":  {...},   # the caller's payload: state dicts, flat vectors, counters
     "config": {...},   # the resolved job config that made it (plain dict)
     "meta":   {...}}   # dataset metadata; "layout" = feature layout per role

``meta["layout"]`` is ``{role: {"role", "channels", "in_features"}}`` (state channels,
the action excluded; :func:`feature_layout`). :func:`load_checkpoint` compares any
``expect`` dict against ``meta`` key by key and raises :class:`CheckpointError` naming the
first field that differs, e.g. ``meta.layout.prey.channels``, so a policy trained on a
prey-only expert cannot silently be loaded for a predator-prey run.

Modules are stored with :func:`module_entry` (class name, constructor kwargs, state dict)
and rebuilt with :func:`build_module`; :func:`save_modules` / :func:`load_modules` do that
for a ``{role: module}`` dict.
"""

from __future__ import annotations

import json
import os
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ppgail.data.schema import atomic_path

FORMAT = "ppgail.checkpoint"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable or does not match what the caller expects."""


def _plain(obj: Any) -> Any:
    """JSON-like plain data (dicts, lists, str, numbers, bool, None) for ``weights_only``."""
    return json.loads(json.dumps(obj, default=str))


def feature_layout(ds) -> dict[str, dict[str, Any]]:
    """Feature layout of every role of an :class:`~ppgail.data.tensors.ExpertDataset`:
    ``{role: {"role", "channels" (state channels), "in_features"}}``."""
    out = {}
    for role, t in ds.roles.items():
        chans = list(t.channels)
        if len(chans) == t.x.shape[-1]:  # names include the action channel
            chans = chans[:-1]
        out[role] = {"role": role, "channels": chans, "in_features": int(t.x.shape[-1]) - 1}
    return out


def dataset_meta(ds) -> dict[str, Any]:
    """What a checkpoint records about the data that made it."""
    src = ds.meta if isinstance(ds.meta, Mapping) else {}
    return _plain({
        "layout": feature_layout(ds),
        "n_prey": int(ds.n_prey),
        "n_predators": int(ds.n_predators),
        "scaling": dict(ds.scaling),
        "source": {k: v for k, v in src.items() if k != "report"},
    })


def save_checkpoint(path: str | os.PathLike, state: dict, config: Mapping | None = None,
                    meta: Mapping | None = None) -> Path:
    """Write ``{"state", "config", "meta"}`` to ``path`` atomically; returns the path."""
    path = Path(path)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "state": state,
        "config": _plain(dict(config or {})),
        "meta": _plain(dict(meta or {})),
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def _compare(expected: Any, found: Any, where: str) -> str | None:
    if isinstance(expected, Mapping):
        if not isinstance(found, Mapping):
            return f"{where} is {found!r} but a mapping with {sorted(expected)} was expected"
        for k, v in expected.items():
            if k not in found:
                return f"{where}.{k} is missing (expected {v!r}; found keys {sorted(found)})"
            msg = _compare(v, found[k], f"{where}.{k}")
            if msg:
                return msg
        return None
    if isinstance(expected, (list, tuple)) and isinstance(found, (list, tuple)):
        if list(expected) != list(found):
            return f"{where} is {list(found)!r} but {list(expected)!r} was expected"
        return None
    if expected != found:
        return f"{where} is {found!r} but {expected!r} was expected"
    return None


def load_checkpoint(path: str | os.PathLike, expect: Mapping | None = None,
                    map_location: str | torch.device | None = "cpu") -> dict:
    """Read a checkpoint; with ``expect`` (a subset of ``meta``, e.g.
    ``{"layout": feature_layout(ds)}``) check it and raise :class:`CheckpointError` naming
    the first differing field."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        # a payload with non-tensor Python objects (our own files only): full unpickling
        try:
            ckpt = torch.load(path, map_location=map_location, weights_only=False)
        except Exception as e:  # noqa: BLE001
            raise CheckpointError(f"{path}: not a readable ppgail checkpoint ({e})") from e
    except Exception as e:  # noqa: BLE001 - any other failure is "not a checkpoint"
        raise CheckpointError(f"{path}: not a readable ppgail checkpoint ({e})") from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a ppgail checkpoint (format {FORMAT!r} expected)")
    if expect:
        msg = _compare(dict(expect), ckpt.get("meta", {}), "meta")
        if msg:
            raise CheckpointError(
                f"{path}: checkpoint does not match the current data: {msg}. It was made for "
                "another feature layout (expert / predator count / channels); retrain it or "
                "point the path at the matching checkpoint"
            )
    return ckpt


# -- modules --------------------------------------------------------------------------------
def _registry() -> dict[str, type]:
    from ppgail.models.critic import Critic
    from ppgail.models.encoder import TransitionEncoder
    from ppgail.models.policy import ModularPolicy

    return {c.__name__: c for c in (ModularPolicy, TransitionEncoder, Critic)}


def module_entry(module: nn.Module) -> dict:
    """``{"class", "kwargs", "state_dict"}`` of a ppgail module (CPU tensors)."""
    return {
        "class": type(module).__name__,
        "kwargs": _plain(module.init_kwargs()),
        "state_dict": {k: v.detach().cpu() for k, v in module.state_dict().items()},
    }


def build_module(entry: Mapping, device: str | torch.device | None = None) -> nn.Module:
    """Rebuild a module from :func:`module_entry`."""
    reg = _registry()
    name = entry.get("class")
    if name not in reg:
        raise CheckpointError(f"unknown module class {name!r} in checkpoint (known: {sorted(reg)})")
    mod = reg[name](**entry["kwargs"])
    mod.load_state_dict(entry["state_dict"])
    return mod.to(device) if device is not None else mod


def save_modules(path: str | os.PathLike, modules: Mapping[str, nn.Module],
                 config: Mapping | None = None, meta: Mapping | None = None,
                 extra: Mapping | None = None) -> Path:
    """Save ``{role: module}`` (plus ``extra`` payload) as one checkpoint."""
    state = {"modules": {r: module_entry(m) for r, m in modules.items()}, **dict(extra or {})}
    return save_checkpoint(path, state, config, meta)


def load_modules(path: str | os.PathLike, expect: Mapping | None = None,
                 device: str | torch.device | None = None,
                 kind: type | None = None) -> dict[str, nn.Module]:
    """``{role: module}`` from :func:`save_modules` (checked against ``expect``; with
    ``kind`` every module must be of that class)."""
    ckpt = load_checkpoint(path, expect)
    entries = ckpt.get("state", {}).get("modules")
    if not isinstance(entries, Mapping):
        raise CheckpointError(f"{path}: checkpoint holds no modules")
    out = {}
    for role, entry in entries.items():
        if kind is not None and entry.get("class") != kind.__name__:
            raise CheckpointError(
                f"{path}: module {role!r} is a {entry.get('class')}, expected {kind.__name__}"
            )
        out[role] = build_module(entry, device)
    return out


# -- policies of a GAIL / BC checkpoint ----------------------------------------------------
def _roles(n_predators: int) -> tuple[str, ...]:
    return ("predator", "prey") if int(n_predators) else ("prey",)


def read_checkpoint(path: str | os.PathLike, ds=None, dataset: str = "the dataset"
                    ) -> tuple[dict, dict, dict]:
    """``(state, config, meta)`` of a checkpoint written by :func:`save_checkpoint`. With
    ``ds`` (an ``ExpertDataset``, named ``dataset`` in messages) the recorded roles and
    feature layout must match it: otherwise a :class:`CheckpointError` naming the checkpoint,
    the dataset and both layouts."""
    blob = load_checkpoint(path, None)
    meta = dict(blob.get("meta") or {})
    if ds is not None and "layout" in meta:
        want = feature_layout(ds)
        have = meta["layout"] if isinstance(meta["layout"], Mapping) else {}
        if sorted(have) != sorted(want):
            raise CheckpointError(
                f"checkpoint {path} has roles {sorted(have)} but {dataset} has roles "
                f"{sorted(want)} ({int(ds.n_predators)} predator(s)): it was trained for another "
                "expert; pass the matching checkpoint or expert")
        try:
            load_checkpoint(path, {"layout": want})
        except CheckpointError as e:
            raise CheckpointError(
                f"{e} [checkpoint {path} vs {dataset}: checkpoint layout "
                f"{ {r: have[r].get('channels') for r in have} }, dataset layout "
                f"{ {r: want[r]['channels'] for r in want} }]") from None
    return dict(blob.get("state") or {}), dict(blob.get("config") or {}), meta


def rollout_weights(state: Mapping, role: str) -> Mapping:
    """The weights a GAIL run rolls out for ``role``: its EMA's once the EMA holds weights
    (stabiliser ``ema``; what the run's own curves, final verdicts and ``best.pt`` use), else
    the online policy's. ``last.pt`` keeps both (the online weights are needed to resume)."""
    sd = state["policies"][role]
    ema = (state.get("emas") or {}).get(role)
    if isinstance(ema, Mapping) and bool(ema.get("initted", False)):
        w = {k[len("ema_model."):]: v for k, v in ema.items() if k.startswith("ema_model.")}
        if set(w) == set(sd):
            return w
    return sd


def build_policies(state: Mapping, ds, policy_cfg, device, where: str,
                   dataset: str = "the dataset") -> dict[str, nn.Module]:
    """``{role: ModularPolicy}`` of every role of ``ds`` from a checkpoint payload: either
    ``{"modules": {role: module_entry}}`` (:func:`save_modules`, e.g. BC) or
    ``{"policies": {role: state_dict}}`` with ``"policy_kwargs"`` (the GAIL trainer; the
    :func:`rollout_weights`, so ``last.pt`` gives the EMA policies the run rolled out), falling
    back to the ``policy`` config for the constructor. A missing role or a policy whose input
    width differs from the dataset's raises :class:`CheckpointError` naming both."""
    from ppgail.models.policy import ModularPolicy

    entries = state.get("modules")
    sds = state.get("policies")
    if not isinstance(entries, Mapping) and not isinstance(sds, Mapping):
        raise CheckpointError(
            f"{where}: the checkpoint holds neither 'modules' nor 'policies' (keys: {sorted(state)})")
    kwargs = state.get("policy_kwargs") or {}
    have = entries if isinstance(entries, Mapping) else sds
    out = {}
    for role in _roles(ds.n_predators):
        if role not in have:
            raise CheckpointError(
                f"{where}: no {role} policy in the checkpoint (it has {sorted(have)}), but "
                f"{dataset} has roles {list(_roles(ds.n_predators))}")
        f_in = int(ds.roles[role].x.shape[-1]) - 1
        if isinstance(entries, Mapping):
            pol = build_module(entries[role])
        else:
            pol = (ModularPolicy(**kwargs[role]) if role in kwargs
                   else ModularPolicy.from_cfg(policy_cfg, f_in, role))
        if not isinstance(pol, ModularPolicy) or pol.in_features != f_in:
            raise CheckpointError(
                f"{where}: the {role} entry is a {type(pol).__name__} with "
                f"{getattr(pol, 'in_features', '?')} input channels, but {dataset} has "
                f"{f_in} {role} state channels {list(ds.roles[role].channels[:f_in])}")
        if not isinstance(entries, Mapping):
            pol.load_state_dict(rollout_weights(state, role))
        out[role] = pol.to(device).eval()
    return out


def load_policies(path: str | os.PathLike, ds, policy_cfg=None, device="cpu",
                  dataset: str = "the dataset", online: bool = False
                  ) -> tuple[dict[str, nn.Module], dict]:
    """``({role: ModularPolicy}, meta)`` of a GAIL (``best.pt`` / ``last.pt``) or BC checkpoint,
    checked against ``ds`` (:func:`read_checkpoint`, :func:`build_policies`). A GAIL checkpoint
    gives the weights the run rolls out (:func:`rollout_weights`: the EMA's once it holds
    weights), or with ``online`` the ones the trainer updates. The thesis' EMA (stabiliser
    ``ema``, §4.5: beta 0.9 every 5th generation) lags those by about 50 generations."""
    state, _, meta = read_checkpoint(path, ds, dataset)
    if online:
        state = {k: v for k, v in state.items() if k != "emas"}
    return build_policies(state, ds, policy_cfg, device, str(path), dataset), meta


@torch.no_grad()
def random_policies(ref: Mapping[str, nn.Module], generator: torch.Generator,
                    device=None) -> dict[str, nn.Module]:
    """Freshly initialised policies with the architecture of ``ref`` (the random baseline of
    appendix E): every weight and bias ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (the
    ``nn.Linear`` default range), drawn from ``generator`` (CPU)."""
    from ppgail.models.policy import ModularPolicy

    out = {}
    for role, p in ref.items():
        pol = ModularPolicy(**p.init_kwargs())
        for mod in pol.modules():
            if isinstance(mod, nn.Linear):
                bound = 1.0 / float(mod.in_features) ** 0.5
                mod.weight.uniform_(-bound, bound, generator=generator)
                if mod.bias is not None:
                    mod.bias.uniform_(-bound, bound, generator=generator)
        out[role] = pol.to(device if device is not None else next(p.parameters()).device).eval()
    return out
