"""Identities over a whole video: fragments -> exactly N prey identities (idtracker.ai-style).

:func:`identify_recording` takes one recording's cleaned tracks (``ppgail.video.clean``) and
its video and

1. takes the number of prey N from ``n_prey`` or, if not given, the stable modal number of
   detections per frame (:func:`ppgail.video.fragments.estimate_count`);
2. cuts the tracks into individual and crossing fragments at merges, crossings and close
   encounters (``split_distance`` body lengths; :mod:`ppgail.video.fragments`);
3. trains the appearance CNN (:mod:`ppgail.video.appearance`) on the crops of the best
   global fragment (all N fish visible and separate), adds the other global fragments it
   identifies with certainty (one accumulation round) and trains on, holding out the last part
   of each fragment's crops to measure its own identification accuracy;
4. assigns every fragment to one of N identities. The fragments of the anchor global fragment
   get identities 1..N. The others are taken in time order away from the anchor (forwards,
   then backwards), in groups of fragments that start together and overlap in time; each group
   is matched to the identities free over its whole span with
   ``scipy.optimize.linear_sum_assignment`` on the cost ``-log p_appearance(k) + motion(k)``,
   ``motion`` being the Gaussian negative log-likelihood of the fragment's start given
   identity ``k``'s last position and velocity (its spread grows with the gap). Two fragments
   overlapping in time never share an identity. Without enough global fragments the
   appearance term is left out (motion-only, marked in the report).

5. fills the gaps inside each identity that begin and end beside the predator along the
   predator's track (the prey was under it or hidden by it; up to ``predator_gap`` frames,
   ``predator_reach_bl``); the assignment already expects such a prey to come out beside
   the predator, however long it was hidden. Then it
   fills the other gaps inside each identity of up to ``fill_gap`` frames by linear interpolation
   (``confidence`` NaN: not detected), as idtracker.ai interpolates its crossings: a prey
   swimming under the predator or in a tight crossing is not seen, but the identity knows
   where it went in and where it came out.

Rows of fragments that get no identity (more fish visible than N) are left out and listed in
the report with their frames, with a warning. Fragments are cut where they enter or leave the
frames with more than N prey, so what is left out lies in those frames only. The predator
(``track_id`` 0) is kept as is.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import pandas as pd
import torch
from scipy.optimize import linear_sum_assignment

from ppgail.seeding import generator
from ppgail.video.appearance import (
    calibrate_temperature,
    extract_crops,
    headings,
    holdout_mask,
    log_softmax,
    predict_logits,
    train_idnet,
)
from ppgail.video.clean import fill_gaps
from ppgail.video.fragments import cut_fragments, estimate_count, global_fragments
from ppgail.video.io import probe

log = logging.getLogger(__name__)
BIG = 1e9

DEFAULTS: dict[str, Any] = {
    "n_prey": None, "split_distance": 1.0, "crop_px": 20, "crop_bl": 1.2,
    "crops_per_fragment": 16, "train_crops_per_fragment": 60, "min_crops_per_identity": 20,
    "holdout": 0.2, "min_accuracy": 0.5, "epochs": 60, "batch": 128, "lr": 1e-2, "width": 16, "threads": 1, "accumulate": 8,
    "accumulate_certainty": 0.8, "evidence_crops": 4, "appearance_weight": 1.0,
    "motion_sigma_bl": 0.5, "motion_sigma_growth": 0.3, "max_extrapolation": 10,
    "new_identity_cost": 12.0, "same_track_bonus": 2.0, "group_window": 3, "min_confidence": 0.6, "edge_frames": 30,
    "max_listed": 200, "fill_gap": 15, "predator_reach_bl": 3.0, "predator_gap": 300,
}


class IdentityError(ValueError):
    """Bad input to the identity stage; the message names the key or file."""


def options(node: dict | None) -> dict[str, Any]:
    o = {**DEFAULTS, **{k: v for k, v in dict(node or {}).items() if k not in ("enabled", "input", "report")}}
    unknown = sorted(set(o) - set(DEFAULTS))
    if unknown:
        raise IdentityError(f"identity: unknown option(s) {unknown}; known: {sorted(DEFAULTS)}")
    for k in ("split_distance", "crop_bl", "motion_sigma_bl"):
        if not float(o[k]) > 0:
            raise IdentityError(f"identity.{k} must be > 0, got {o[k]!r}")
    if not 0 <= float(o["holdout"]) < 1:
        raise IdentityError(f"identity.holdout must be in [0, 1), got {o['holdout']!r}")
    for k in ("fill_gap", "predator_gap"):
        if int(o[k]) < 0:
            raise IdentityError(f"identity.{k} must be >= 0 (frames), got {o[k]!r}")
    if not float(o["predator_reach_bl"]) >= 0:
        raise IdentityError(f"identity.predator_reach_bl must be >= 0 (body lengths), got {o['predator_reach_bl']!r}")
    if o["n_prey"] is not None and int(o["n_prey"]) < 1:
        raise IdentityError(f"identity.n_prey must be >= 1 or null, got {o['n_prey']!r}")
    return o


def _spaced(idx: np.ndarray, k: int) -> np.ndarray:
    return idx if len(idx) <= k else idx[np.linspace(0, len(idx) - 1, k).round().astype(int)]


def _ranges(frames) -> list[list[int]]:
    f = np.unique(np.asarray(frames, np.int64))
    if not len(f):
        return []
    cut = np.flatnonzero(np.diff(f) > 1)
    return [[int(a), int(b)] for a, b in zip(np.r_[f[0], f[cut + 1]], np.r_[f[cut], f[-1]], strict=True)]


def identify_recording(tracks: pd.DataFrame, video, opts: dict, seed: int, body_length: float,
                       n_frames: int | None = None) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Identified tracks of one recording (N prey identities 1..N + the predator) and a report."""
    t0 = time.perf_counter()
    o = options(opts)
    if not body_length or not np.isfinite(body_length) or body_length <= 0:
        raise IdentityError(f"the identity stage needs the prey body length in px, got {body_length!r}")
    probe(video)        # a missing, empty or unreadable video fails here, naming the file, even if motion-only
    role = tracks["role"].astype(str)
    prey, pred = tracks[role == "prey"], tracks[role == "predator"]
    rep: dict[str, Any] = {"warnings": []}
    count = estimate_count(prey, n_frames)
    n = int(o["n_prey"]) if o["n_prey"] is not None else count["n"]
    rep.update(n_prey=n, n_prey_source="given (identity.n_prey / video.n_prey)" if o["n_prey"] is not None
               else "estimated: the modal number of detected prey per frame", count_estimate=count)
    if n < 1:
        raise IdentityError("no prey detected in the tracks: nothing to identify")
    det_counts = prey[prey["confidence"].notna()].groupby("frame").size()
    over = det_counts[det_counts > n].index
    if len(over):
        msg = (f"more prey visible than n_prey={n} in {len(over)} frame(s) {_ranges(over)[:10]}: "
               "the extra fragments get no identity and are listed under 'unassigned'")
        log.warning(msg)
        rep["warnings"].append(msg)
    rep["frames_with_more_prey_than_n"] = _ranges(over)[: o["max_listed"]]
    frag = cut_fragments(prey, body_length, float(o["split_distance"]), cut_at=over)
    T = frag.table.set_index("fragment")
    rep["fragments"] = {"total": int(len(T)), "individual": int((~T["ambiguous"]).sum()),
                        "crossing": int(T["ambiguous"].sum()), "split_distance_bl": float(o["split_distance"])}
    gfs = global_fragments(frag, n)
    rep["global_fragments"] = len(gfs)
    threads = torch.get_num_threads()
    torch.set_num_threads(int(o["threads"]))   # a tiny CNN: more threads only wait on each other
    try:
        app, rep["model"] = _appearance(frag, gfs, video, o, seed, n, body_length)
    finally:
        torch.set_num_threads(threads)
    anchor = _anchor(frag, gfs, n)
    carrier = Carrier.of(pred)
    ident, conf = assign_fragments(T, anchor, app, o, body_length, n, carrier)
    out, listing = _output(frag, T, ident, conf, pred, o)
    rep.update(listing)
    out, rep["under_predator"] = _ride_with_predator(out, carrier, o, body_length)
    out, rep["gap_filling"] = _fill_identity_gaps(out, int(o["fill_gap"]))
    rep["identities"] = _coverage(out, n, tracks, o, rep)
    rep["seconds"] = round(time.perf_counter() - t0, 3)
    return out, rep


def _appearance(frag, gfs, video, o, seed, n, bl):
    """Per-fragment log posterior over identities from the CNN ([F, n], zeros: no model)."""
    T = frag.table.set_index("fragment")
    rows = frag.rows
    app = np.zeros((len(T), n))
    info: dict[str, Any] = {"mode": "motion_only", "heldout_accuracy": None, "chance": 1.0 / n}
    if not gfs:
        info["reason"] = f"no global fragment (no frame with all {n} prey detected and separate)"
        return app, info
    best = gfs[0]
    if n < 2:
        info["reason"] = "a single prey: identity is trivial"
        return app, info
    per_id = min(best["min_length"], int(o["train_crops_per_fragment"]))
    if per_id < int(o["min_crops_per_identity"]):
        info["reason"] = (f"the best global fragment gives {per_id} crops per identity, fewer than "
                          f"identity.min_crops_per_identity={o['min_crops_per_identity']}")
        return app, info
    rows = rows.assign(angle=headings(rows))
    # crop requests: up to crops_per_fragment per individual fragment, more for global-fragment members
    members = {f for g in gfs[: int(o["accumulate"]) + 1] for f in g["fragments"]}
    req_idx = []
    for f, idx in rows.groupby("fragment").indices.items():
        if T.at[f, "ambiguous"]:
            continue
        k = int(o["train_crops_per_fragment"]) if f in members else int(o["crops_per_fragment"])
        req_idx.append(_spaced(idx, k))
    req_idx = np.concatenate(req_idx)
    req = rows.iloc[req_idx]
    crops = extract_crops(video, req, bl, int(o["crop_px"]), float(o["crop_bl"]))
    cf = req["fragment"].to_numpy()
    cframe = req["frame"].to_numpy()
    g = generator(seed, "video.identity.cnn")
    labels = {f: i for i, f in enumerate(best["fragments"])}

    def fit(labels, model=None, epochs=int(o["epochs"])):
        sel = np.isin(cf, list(labels))
        y = np.array([labels[f] for f in cf[sel]])
        held = holdout_mask(cf[sel], cframe[sel], float(o["holdout"]))
        m = train_idnet(crops[sel][~held], y[~held], n, g, epochs=epochs, batch=int(o["batch"]),
                        lr=float(o["lr"]), width=int(o["width"]), model=model)
        acc, temp = None, 1.0
        if held.any():
            z = predict_logits(m, crops[sel][held])
            acc = float((z.argmax(1) == y[held]).mean())
            temp = calibrate_temperature(z, y[held])
        return m, acc, temp, int((~held).sum()), int(held.sum())

    model, acc, temp, n_train, n_held = fit(labels)
    frag_lp = _fragment_log_probs(log_softmax(predict_logits(model, crops), temp), cf, len(T), T.index)
    accepted = 0
    for gf in gfs[1: int(o["accumulate"]) + 1]:     # accumulate global fragments identified with certainty
        fr = gf["fragments"]
        lp = frag_lp[T.index.get_indexer(fr)]
        r, c = linear_sum_assignment(-lp)
        ok = (lp.argmax(1)[r] == c).all() and (np.exp(lp[r, c]) >= float(o["accumulate_certainty"])).all()
        ok = ok and all(labels.get(fr[i], c[j]) == c[j] for j, i in enumerate(r))
        if ok:
            labels.update({fr[i]: int(c[j]) for j, i in enumerate(r)})
            accepted += 1
    if accepted:
        model, acc, temp, n_train, n_held = fit(labels, model, max(1, int(o["epochs"]) // 2))
        frag_lp = _fragment_log_probs(log_softmax(predict_logits(model, crops), temp), cf, len(T), T.index)
    base = {"heldout_accuracy": acc, "chance": 1.0 / n, "temperature": temp, "train_crops": n_train,
            "heldout_crops": n_held, "global_fragments_used": 1 + accepted,
            "anchor_min_length": int(best["min_length"]), "epochs": int(o["epochs"]), "crop_px": int(o["crop_px"])}
    if acc is not None and acc < float(o["min_accuracy"]):
        # a model that cannot tell the individuals apart would only add noise to motion continuity
        return app, {"mode": "motion_only", **base,
                     "reason": f"the appearance model's held-out accuracy {acc:.3f} is below "
                               f"identity.min_accuracy={o['min_accuracy']} (chance {1.0 / n:.3f})"}
    counts = np.bincount(cf, minlength=len(T))
    ncrop = counts[T.index.to_numpy()]
    # crops of one fragment are not independent: its evidence counts as at most evidence_crops crops
    ev = np.minimum(ncrop, int(o["evidence_crops"]))[:, None] * float(o["appearance_weight"])
    app = log_softmax(ev * frag_lp)
    app[T["ambiguous"].to_numpy() | (ncrop == 0)] = 0.0
    info = {"mode": "appearance+motion", **base}
    return app, info


def _fragment_log_probs(lp, cf, n_frag, index):
    """Mean per-crop log-probability of each fragment ([F, n]; zeros for fragments without crops)."""
    out = np.zeros((n_frag, lp.shape[1]))
    pos = pd.Index(index).get_indexer(cf)
    np.add.at(out, pos, lp)
    cnt = np.bincount(pos, minlength=n_frag)[:, None]
    return np.where(cnt > 0, out / np.maximum(cnt, 1), 0.0)


def _anchor(frag, gfs, n) -> tuple[int, list[int]]:
    """Frame and fragments that fix identities 1..N: the best global fragment, or else the
    frame with the most individual fragments (their longest N)."""
    if gfs:
        return gfs[0]["frame"], list(gfs[0]["fragments"])
    r = frag.rows[~frag.rows["ambiguous"]]
    if r.empty:
        r = frag.rows
    if r.empty:
        return 0, []
    f = int(r.groupby("frame").size().idxmax())
    here = r[r["frame"] == f]["fragment"].unique()
    length = frag.table.set_index("fragment")["n"]
    return f, [int(i) for i in length.loc[here].sort_values(ascending=False).index[:n]]


class Carrier:
    """The predator's track as positions at any frame (linear between its rows, NaN outside
    them or across a gap of more than ``max_gap`` frames): where a prey that vanished beside
    it has gone (under it, or hidden by it)."""

    def __init__(self, frames: np.ndarray, xy: np.ndarray, max_gap: int = 5):
        self.f, self.xy, self.max_gap = frames, xy, max_gap

    @classmethod
    def of(cls, pred: pd.DataFrame) -> Carrier | None:
        if pred is None or pred.empty:
            return None
        p = pred.sort_values("frame").drop_duplicates("frame")
        return cls(p["frame"].to_numpy(np.int64), p[["x", "y"]].to_numpy(float))

    def at(self, frames) -> np.ndarray:
        t = np.atleast_1d(np.asarray(frames, float))
        f = self.f
        i = np.clip(np.searchsorted(f, t, side="right"), 1, max(len(f) - 1, 1))   # the row after t
        inside = (t > f[0]) & (t < f[-1]) & (f[np.minimum(i, len(f) - 1)] - f[i - 1] <= self.max_gap)
        ok = np.isin(t, f) | inside
        xy = np.stack([np.interp(t, f, self.xy[:, k]) for k in (0, 1)], 1)
        return np.where(ok[:, None], xy, np.nan)


def assign_fragments(T: pd.DataFrame, anchor, app, o, bl, n, carrier: Carrier | None = None):
    """Identity (0..n-1, -1 none) and confidence per fragment (positions in ``T``).

    With the predator's track (``carrier``), an identity whose last fragment ended within
    ``predator_reach_bl`` body lengths of the predator may have ridden under it: its motion
    cost is also computed for the prediction "still beside the predator, at the same offset"
    (spread: the reach, not growing with the gap), and the lower cost counts."""
    F = len(T)
    ident = np.full(F, -1)
    conf = np.zeros(F)
    pos = {f: i for i, f in enumerate(T.index)}
    t_anchor, members = anchor
    busy: list[list[int]] = [[] for _ in range(n)]      # positions of assigned fragments per identity
    for k, f in enumerate(members[:n]):
        ident[pos[f]], conf[pos[f]] = k, 1.0
        busy[k].append(pos[f])
    s, e = T["start"].to_numpy(), T["end"].to_numpy()
    a = {"s": s, "e": e, "p0": T[["x0", "y0"]].to_numpy(float), "p1": T[["x1", "y1"]].to_numpy(float),
         "v0": T[["vx0", "vy0"]].to_numpy(float), "v1": T[["vx1", "vy1"]].to_numpy(float), "n": T["n"].to_numpy(),
         "tid": T["track_id"].to_numpy(), "sign": 1}
    rev = {"s": -e, "e": -s, "p0": a["p1"], "p1": a["p0"], "v0": -a["v1"], "v1": -a["v0"], "n": a["n"],
           "tid": a["tid"], "sign": -1}
    reach = float(o["predator_reach_bl"]) * bl
    for arr in (a, rev):      # the predator at each fragment's two ends (NaN: none, or reach 0)
        for end, key in (("s", "c0"), ("e", "c1")):
            arr[key] = (carrier.at(arr["sign"] * arr[end]) if carrier is not None and reach > 0
                        else np.full((F, 2), np.nan))
    fwd = [i for i in np.lexsort((-a["n"], s)) if ident[i] < 0 and s[i] > t_anchor]
    bwd = [i for i in np.lexsort((-a["n"], -e)) if ident[i] < 0 and s[i] <= t_anchor]
    for order, arr in ((fwd, a), (bwd, rev)):
        _sweep(order, arr, ident, conf, busy, app, o, bl, n)
    return ident, conf


def _sweep(order, a, ident, conf, busy, app, o, bl, n):
    s, e = a["s"], a["e"]
    sig0, sig1 = float(o["motion_sigma_bl"]) * bl, float(o["motion_sigma_growth"]) * bl
    reach = float(o["predator_reach_bl"]) * bl
    off1 = a["p1"] - a["c1"]                        # offset from the predator where j ended
    rode = np.hypot(*off1.T) <= reach               # NaN (no predator there) compares False
    pending = list(order)
    while pending:
        group = [pending[0]]
        for c in pending[1:]:
            if s[c] > s[group[0]] + int(o["group_window"]):
                break
            if all(s[c] <= e[m] and s[m] <= e[c] for m in group):
                group.append(c)
        for c in group:
            pending.remove(c)
        cost = np.full((len(group), n), BIG)
        for r, f in enumerate(group):
            for k in range(n):
                prev = [j for j in busy[k] if not (e[j] < s[f] or s[j] > e[f])]
                if prev:
                    continue                                  # k is busy during f
                before = [j for j in busy[k] if e[j] < s[f]]
                if before:
                    j = max(before, key=lambda j: e[j])
                    gap = s[f] - e[j]
                    p = a["p1"][j] + a["v1"][j] * min(gap, int(o["max_extrapolation"]))
                    sig = sig0 + sig1 * gap
                    d2 = float(((p - a["p0"][f]) ** 2).sum())
                    m = 0.5 * d2 / sig**2 + 2 * np.log(sig / bl)
                    if rode[j] and gap > 1 and np.isfinite(a["c0"][f]).all():
                        # hidden by the predator: it comes out beside it, the offset kept
                        d2c = float(((a["c0"][f] + off1[j] - a["p0"][f]) ** 2).sum())
                        sc = sig0 + reach
                        m = min(m, 0.5 * d2c / sc**2 + 2 * np.log(sc / bl))
                    if a["tid"][j] == a["tid"][f] and gap <= int(o["group_window"]):
                        m -= float(o["same_track_bonus"])    # the tracker linked them
                else:
                    m = float(o["new_identity_cost"])
                cost[r, k] = m - app[f, k]
        rows, cols = linear_sum_assignment(cost)
        for r, k in zip(rows, cols, strict=True):
            if cost[r, k] >= BIG:
                continue
            f = group[r]
            free = cost[r] < BIG
            z = -cost[r, free]
            p = np.exp(z - z.max())
            conf[f] = float(p[np.flatnonzero(free).tolist().index(k)] / p.sum())
            ident[f] = k
            busy[k].append(f)


def _output(frag, T, ident, conf, pred, o):
    pos = {f: i for i, f in enumerate(T.index)}
    rows = frag.rows
    fi = rows["fragment"].map(pos).to_numpy()
    k = ident[fi]
    keep = k >= 0
    prey = rows[keep].assign(track_id=(k[keep] + 1).astype(np.int64))
    cols = ["recording", "frame", "track_id", "role", "x", "y", "confidence"]
    out = pd.concat([pred[cols], prey[cols]], ignore_index=True).sort_values(["frame", "track_id"], kind="stable")
    mx = int(o["max_listed"])
    un = [{"fragment": int(f), "frames": [int(T.at[f, "start"]), int(T.at[f, "end"])], "rows": int(T.at[f, "n"])}
          for i, f in enumerate(T.index) if ident[i] < 0]
    low = [{"fragment": int(f), "identity": int(ident[i] + 1), "frames": [int(T.at[f, "start"]), int(T.at[f, "end"])],
            "rows": int(T.at[f, "n"]), "confidence": round(float(conf[i]), 3), "crossing": bool(T.at[f, "ambiguous"])}
           for i, f in enumerate(T.index) if ident[i] >= 0 and conf[i] < float(o["min_confidence"])]
    if un:
        log.warning("%d fragment(s) (%d rows) got no identity (more prey than n_prey at once)",
                    len(un), sum(u["rows"] for u in un))
    return out.reset_index(drop=True), {
        "unassigned": {"fragments": len(un), "rows": int(sum(u["rows"] for u in un)), "list": un[:mx]},
        "low_confidence": {"threshold": float(o["min_confidence"]), "fragments": len(low),
                           "rows": int(sum(u["rows"] for u in low)), "list": low[:mx]}}


def _ride_with_predator(out: pd.DataFrame, carrier: Carrier | None, o: dict, bl: float):
    """Step 5a: a gap of 2 to ``predator_gap`` frames inside a prey identity that begins and
    ends within ``predator_reach_bl`` body lengths of the predator is filled along the
    predator's track, the prey's offset from it interpolated between the two ends (the prey
    was under the predator or hidden by it; ``confidence`` NaN). Gaps at the ends of the
    video are left open: a prey may also have been eaten."""
    reach, max_gap = float(o["predator_reach_bl"]) * bl, int(o["predator_gap"])
    rep = {"reach_bl": float(o["predator_reach_bl"]), "max_gap": max_gap, "gaps_filled": 0, "rows_added": 0}
    if carrier is None or reach <= 0 or max_gap < 2:
        return out, rep
    is_prey = out["role"].astype(str) == "prey"
    new = []
    for k, g in out[is_prey].sort_values("frame", kind="stable").groupby("track_id"):
        f, xy = g["frame"].to_numpy(), g[["x", "y"]].to_numpy(float)
        for i in np.flatnonzero((np.diff(f) > 1) & (np.diff(f) <= max_gap + 1)):
            fa, fb = int(f[i]), int(f[i + 1])
            span = np.arange(fa, fb + 1)
            c = carrier.at(span)
            if not np.isfinite(c).all():
                continue                                   # the predator itself was lost meanwhile
            oa, ob = xy[i] - c[0], xy[i + 1] - c[-1]
            if np.hypot(*oa) > reach or np.hypot(*ob) > reach:
                continue
            w = ((span[1:-1] - fa) / (fb - fa))[:, None]
            p = c[1:-1] + (1 - w) * oa + w * ob
            r = g.iloc[i]
            new.append(pd.DataFrame({"recording": r["recording"], "frame": span[1:-1], "track_id": k,
                                     "role": r["role"], "x": p[:, 0], "y": p[:, 1], "confidence": np.nan}))
            rep["gaps_filled"] += 1
            rep["rows_added"] += len(p)
    if new:
        out = pd.concat([out, *new], ignore_index=True).sort_values(["frame", "track_id"], kind="stable")
    return out.reset_index(drop=True), rep


def _fill_identity_gaps(out: pd.DataFrame, max_gap: int) -> tuple[pd.DataFrame, dict]:
    """Step 5: interpolate the prey identities' gaps of up to ``max_gap`` frames."""
    is_prey = out["role"].astype(str) == "prey"
    prey = out[is_prey].sort_values(["recording", "track_id", "frame"], kind="stable").reset_index(drop=True)
    prey, rep = fill_gaps(prey, max_gap)
    out = pd.concat([out[~is_prey], prey], ignore_index=True).sort_values(["frame", "track_id"], kind="stable")
    return out.reset_index(drop=True), rep


def _coverage(out, n, tracks, o, rep):
    f0, f1 = int(tracks["frame"].min()), int(tracks["frame"].max())
    span = f1 - f0 + 1
    prey = out[out["role"].astype(str) == "prey"]
    ids = {}
    edge = int(o["edge_frames"])
    late, early = [], []
    for k in range(1, n + 1):
        r = prey[prey["track_id"] == k]
        if r.empty:
            ids[str(k)] = {"coverage": 0.0, "first": None, "last": None}
            late.append(k)
            continue
        a, b = int(r["frame"].min()), int(r["frame"].max())
        ids[str(k)] = {"coverage": round(len(r) / span, 4), "first": a, "last": b}
        if a > f0 + edge:
            late.append(k)
        if b < f1 - edge:
            early.append(k)
    rep["entering_leaving"] = {"edge_frames": edge, "start_late": late, "end_early": early,
                               "flag": bool(late or early)}
    if late or early:
        rep["warnings"].append(f"identities starting late {late} / ending early {early}: animals may "
                               "enter or leave the view, or were not detected there")
    return ids
