"""The expert dataset: windows of features, masks and arena states (thesis §3.2.2, eq. 5).

``build_dataset(tracks_df, meta, cfg)`` turns any tracks table (simulated or tracked from
video) into an :class:`ExpertDataset` (container and file format: :mod:`ppgail.data.dataset`,
re-exported here); ``save_dataset`` / ``load_dataset`` store it as one
``torch.save`` file of plain tensors and dicts (``paths.tensors``).

Per role ``r`` in ``{"predator", "prey"}`` (no predator for prey-only experts)::

    roles[r].x           [B, T, A_r, N_r, F_r + 1] float32, the LAST channel is the action
    roles[r].mask        [B, T, A_r, N_r] bool     neighbour present (and focal present)
    roles[r].agent_mask  [B, T, A_r] bool          focal present
    roles[r].channels    names of the F_r + 1 channels

plus the arena state of every window frame ``pos [B, T, A, 2]``, ``heading [B, T, A]``,
``present [B, T, A]`` (and ``vel``), ``split`` ({"train", "val"} -> window indices),
``weight [B]`` (attack oversampling), ``attack [B]``, ``scaling`` (width, height,
dist_scale, max_speed, max_turn, dt, prey_speed, pred_speed, step_size) and ``meta``.
State channels come from :func:`ppgail.data.features.scene_features` only (the arena's
observation code); the action channel is the focal agent's action at that frame, zero where
the neighbour (or the focal agent) is masked. Absent agents have zero position/heading.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch

from ppgail.data.checks import DatasetError, check_arena, check_positions, count_out_of_order
from ppgail.data.dataset import (  # noqa: F401 - the dataset API lives here for its users
    FORMAT,
    ROLES,
    VERSION,
    ExpertDataset,
    RoleTensors,
    _plain,
    load_dataset,
    save_dataset,
)
from ppgail.data.features import arena_dist_scale, channel_names, scene_features
from ppgail.data.kinematics import Kinematics, derive_kinematics
from ppgail.data.schema import coerce_tracks, validate_tracks
from ppgail.data.windows import (
    MODES,
    WindowRule,
    cap_windows,
    count_windows,
    find_windows,
    mark_attacks,
    read_attacks,
    select_agents,
    split_windows,
)

# --------------------------------------------------------------------------- build


@dataclass
class BuildResult:
    """Everything :func:`build` computed; the stage writes its reports from it."""

    dataset: ExpertDataset
    kinematics: Kinematics
    windows: pd.DataFrame
    counts: pd.DataFrame
    report: dict[str, Any]


def _get(node, key, default=None):
    try:
        v = node.get(key, default)
    except AttributeError:
        v = getattr(node, key, default)
    return default if v is None else v


def build(
    tracks_df: pd.DataFrame, meta: dict[str, Any], cfg, source: str | None = None,
    progress: bool = False,
) -> BuildResult:
    """Build the dataset and the numbers of its report (see :func:`build_dataset`)."""
    w = cfg.windows
    env = cfg.env
    expert = cfg.expert
    n_predators = int(expert.n_predators)
    raw = coerce_tracks(tracks_df, source)
    out_of_order = count_out_of_order(raw)
    df = validate_tracks(raw, source)
    if df.empty:
        raise DatasetError(f"{source or 'tracks'}: the tracks table has no rows")
    recs_meta = (meta or {}).get("recordings", {})
    names = list(pd.unique(df["recording"]))
    missing = [n for n in names if n not in recs_meta]
    if missing:
        raise DatasetError(f"{source or 'tracks'}: no metadata for recording(s) {missing}")
    arena = check_arena(recs_meta, names, env)
    check_positions(df, arena, str(_get(env, "boundary", "reflect")), source)
    max_speed, max_turn = float(env.max_speed), float(env.max_turn)
    kin = derive_kinematics(df, recs_meta, n_predators=n_predators, max_speed=max_speed,
                            max_turn=max_turn, progress=progress)
    recs = kin.recordings
    T = int(w.length)
    longest = max(recs, key=lambda r: r.n_frames)
    if longest.n_frames < T + 2:
        raise DatasetError(
            f"windows.length={T} needs {T + 2} consecutive frames (one before for the velocity, "
            f"one after for the action) but the longest recording {longest.name!r} has "
            f"{longest.n_frames} frames; lower windows.length"
        )
    max_prey_slots = max(r.n_prey_slots for r in recs)
    strict_n = int(_get(w, "n_prey", None) or _get(expert, "n_prey", None) or max_prey_slots)
    rule = WindowRule(
        mode=str(w.mode), length=T, stride=int(_get(w, "stride", 1)),
        min_present=float(_get(w, "min_present", 0.8)), n_prey=strict_n,
        require_predator=bool(_get(w, "require_predator", True)),
    )
    counts = count_windows(recs, rule, range(1, int(_get(w, "report_max_length", 15)) + 1))
    windows = find_windows(recs, rule)
    if windows.empty:
        usable = {r.name: int(r.usable.sum()) for r in recs}
        other = [m for m in MODES if m != rule.mode][0]
        n_other = len(find_windows(recs, rule.with_mode(other)))
        hint = (f"strict needs exactly {n_predators} predator(s) + {strict_n} prey usable in "
                "every frame (windows.n_prey)" if rule.mode == "strict" else
                f"masked needs >= {rule.min_present:g} of the prey (windows.min_present)"
                + (" and the predator (windows.require_predator)" if n_predators else "")
                + " usable in every frame")
        raise DatasetError(
            f"{source or 'tracks'}: no windows of length {T} in mode {rule.mode!r} ({hint}); "
            f"usable agent-frames per recording: {usable}; mode {other!r} would give {n_other}. "
            "Lower windows.length, change windows.mode or windows.min_present"
        )
    n_prey_agents = strict_n if rule.mode == "strict" else max_prey_slots
    if n_predators == 0 and n_prey_agents < 2:
        raise DatasetError(f"a prey-only dataset needs >= 2 prey, the tracks have {n_prey_agents}")

    # attacks
    attacks_csv = _get(expert, "attacks_csv", None)
    attack_weight = float(_get(expert, "attack_weight", 1.0))
    if attack_weight <= 0:
        raise DatasetError(f"expert.attack_weight must be > 0, got {attack_weight}")
    attacks = read_attacks(attacks_csv) if attacks_csv else None
    unknown_att = sorted(set(attacks["recording"]) - set(names)) if attacks is not None else []
    windows["attack"] = mark_attacks(windows, attacks)
    found = len(windows)
    max_windows = _get(w, "max_windows", None)
    if max_windows is not None and int(max_windows) < 1:
        raise DatasetError(f"windows.max_windows must be >= 1 or null, got {max_windows}")
    windows = windows.iloc[cap_windows(windows, max_windows, windows["attack"].to_numpy())]
    windows = windows.reset_index(drop=True)

    # split
    windows["split"], split_info = split_windows(
        windows, recs, split=str(_get(w, "split", "recording")),
        val_fraction=float(_get(w, "val_fraction", 0.2)), length=T,
        block_frames=_get(w, "block_frames", None), seed=int(_get(cfg, "seed", 0)),
    )
    dropped = int((windows["split"] == "drop").sum())
    windows = windows[windows["split"] != "drop"].reset_index(drop=True)
    if not (windows["split"] == "train").any():
        raise DatasetError(f"{source or 'tracks'}: no training windows left after the split "
                           f"({split_info})")

    ds = assemble(windows, kin, rule, n_predators, n_prey_agents, arena, cfg,
                  attack_weight, progress=progress)
    n_val = int(ds.split["val"].numel())
    warnings = []
    if float(_get(w, "val_fraction", 0.2)) > 0 and n_val == 0:
        warnings.append("windows.val_fraction > 0 but the validation split is empty "
                        "(too few recordings/blocks)")
    if unknown_att:
        warnings.append(f"attacks CSV names recording(s) not in the tracks: {unknown_att}")
    report = {
        "source": str(source) if source else None,
        "recordings": len(recs),
        "rows": int(len(df)),
        "rows_out_of_order": out_of_order,
        "frames": {r.name: r.n_frames for r in recs},
        "slots": {r.name: r.n_slots for r in recs},
        "mode": rule.mode,
        "length": T,
        "stride": rule.stride,
        "strict_n_prey": strict_n,
        "n_agents": n_predators + n_prey_agents,
        "n_prey": n_prey_agents,
        "n_predators": n_predators,
        "windows": int(len(windows)),
        "windows_found": int(found),
        "windows_capped": int(found - len(windows) - dropped),
        "windows_per_split": {s: int((windows["split"] == s).sum()) for s in ("train", "val")},
        "attack_windows": {s: int((windows["attack"] & (windows["split"] == s)).sum())
                           for s in ("train", "val")},
        "windows_dropped_at_split": dropped,
        "split": split_info,
        "clipped": kin.counts,
        "warnings": warnings,
        "dataset_bytes": int(sum(t.x.numel() * 4 + t.mask.numel() for t in ds.roles.values())),
    }
    ds.meta["report"] = report
    ds.meta["source"] = _plain(meta or {})  # the tracks file's metadata (per recording, ...)
    ds.meta["tracks"] = str(source) if source else None
    return BuildResult(dataset=ds, kinematics=kin, windows=windows, counts=counts, report=report)


def build_dataset(tracks_df: pd.DataFrame, meta: dict[str, Any], cfg) -> ExpertDataset:
    """The expert dataset of a tracks table (``meta`` as returned by ``read_tracks``).

    Uses ``cfg.windows`` (mode, length, stride, min_present, n_prey, require_predator, split,
    val_fraction, block_frames), ``cfg.env`` (max_speed, max_turn, speeds, step size, arena
    size: must match the tracks metadata), ``cfg.expert`` (n_predators, attacks_csv,
    attack_weight) and ``cfg.seed``. Raises :class:`DatasetError` / ``TracksError`` with the
    recording, frame and column at fault; never returns an empty dataset.
    """
    return build(tracks_df, meta, cfg).dataset


def _gather(arr: np.ndarray, frames: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """``arr [F, S, ...]`` at ``frames [W, T]`` x ``slots [W, A]`` (-1 -> zeros)."""
    safe = np.maximum(slots, 0)
    out = arr[frames[:, :, None], safe[:, None, :]]
    pad = (slots < 0)[:, None, :]
    pad = pad.reshape(pad.shape + (1,) * (out.ndim - 3))
    return np.where(pad, np.zeros((), dtype=out.dtype), out)


def assemble(windows, kin, rule, n_predators, n_prey_agents, arena, cfg, attack_weight,
             progress=False, chunk: int = 256) -> ExpertDataset:
    """Stack the windows' arena states and compute their features with ``scene_features``."""
    T = rule.length
    A = n_predators + n_prey_agents
    B = len(windows)
    pos = np.zeros((B, T, A, 2), np.float32)
    vel = np.zeros((B, T, A, 2), np.float32)
    heading = np.zeros((B, T, A), np.float32)
    act = np.zeros((B, T, A), np.float32)
    present = np.zeros((B, T, A), bool)
    tids = np.full((B, A), -1, np.int64)
    for r, grp in windows.groupby("rec", sort=True):
        rec = kin.recordings[int(r)]
        rows = grp.index.to_numpy()
        starts = grp["start"].to_numpy()
        slots = select_agents(rec, starts, T, n_prey_agents)
        frames = starts[:, None] + np.arange(T)[None, :]
        u = _gather(rec.usable, frames, slots)
        present[rows] = u
        pos[rows] = np.where(u[..., None], _gather(np.nan_to_num(rec.pos), frames, slots), 0)
        vel[rows] = np.where(u[..., None], _gather(rec.vel, frames, slots), 0)
        heading[rows] = np.where(u, _gather(rec.heading, frames, slots), 0)
        act[rows] = np.where(u, _gather(rec.action, frames, slots), 0)
        # the track id of each agent (constant over the window: checked by the window rule)
        tid = np.where(u, _gather(rec.tid, frames, slots), -1).max(axis=1)
        tids[rows] = tid
    pos_t, vel_t = torch.from_numpy(pos), torch.from_numpy(vel)
    head_t, pres_t = torch.from_numpy(heading), torch.from_numpy(present)
    act_t = torch.from_numpy(act)
    dist_scale = arena_dist_scale(arena["width"], arena["height"])
    max_speed = float(cfg.env.max_speed)
    role_names = ROLES if n_predators else ("prey",)
    roles: dict[str, RoleTensors] = {}
    rng = range(0, B, chunk)
    if progress:
        from tqdm import tqdm

        rng = tqdm(rng, desc="features", unit="chunk")
    for i in rng:
        sl = slice(i, i + chunk)
        feats = scene_features(pos_t[sl], vel_t[sl], head_t[sl], pres_t[sl], n_predators,
                               dist_scale=dist_scale, max_speed=max_speed)
        for r, f in feats.items():
            if r not in roles:  # preallocate: no second copy of the largest tensor
                a_r, n_r, f_r = f.x.shape[-3:]
                roles[r] = RoleTensors(
                    x=torch.empty((B, T, a_r, n_r, f_r + 1), dtype=torch.float32),
                    mask=torch.empty((B, T, a_r, n_r), dtype=torch.bool),
                    agent_mask=torch.empty((B, T, a_r), dtype=torch.bool),
                    channels=(*channel_names(r, n_predators), "action"),
                )
            focal = slice(0, n_predators) if r == "predator" else slice(n_predators, A)
            out = roles[r]
            out.x[sl, ..., :-1] = f.x
            out.x[sl, ..., -1] = torch.where(f.mask, act_t[sl][..., focal, None],
                                             torch.zeros(()))
            out.mask[sl] = f.mask
            out.agent_mask[sl] = f.agent_mask
    roles = {r: roles[r] for r in role_names}
    split = {s: torch.from_numpy(np.flatnonzero((windows["split"] == s).to_numpy())).long()
             for s in ("train", "val")}
    attack = torch.from_numpy(windows["attack"].to_numpy(bool).copy())
    weight = torch.where(attack, torch.tensor(float(attack_weight)), torch.tensor(1.0))
    rec_names = [r.name for r in kin.recordings]
    env = cfg.env
    scaling = {
        "width": float(arena["width"]), "height": float(arena["height"]),
        "dist_scale": float(dist_scale), "max_speed": max_speed,
        "max_turn": float(env.max_turn), "dt": float(arena["dt"]),
        "prey_speed": float(env.prey_speed), "pred_speed": float(env.pred_speed),
        "step_size": float(env.step_size),
    }
    try:
        from ppgail.config import to_container

        config = to_container(cfg)
    except Exception:  # a plain namespace in ad-hoc use
        config = {}
    meta = {
        "recordings": rec_names,
        "windows": {"mode": rule.mode, "length": T, "stride": rule.stride,
                    "min_present": rule.min_present, "strict_n_prey": rule.n_prey},
        "config": config,
        "expert": str(_get(cfg.expert, "name", "")),
    }
    return ExpertDataset(
        roles=roles, pos=pos_t, vel=vel_t, heading=head_t, present=pres_t, split=split,
        weight=weight.float(), attack=attack, n_prey=int(n_prey_agents),
        n_predators=int(n_predators), scaling=scaling, meta=meta,
        recording=torch.from_numpy(windows["rec"].to_numpy(np.int64).copy()),
        start_frame=torch.from_numpy(windows["start_frame"].to_numpy(np.int64).copy()),
        track_ids=torch.from_numpy(tids), action=act_t,
    )
