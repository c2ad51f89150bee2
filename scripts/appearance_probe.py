"""Can the identity stage's CNN tell these fish apart? A probe on a rendered episode's ground truth.

    PYTHONPATH=src python scripts/appearance_probe.py <episode dir> --start 100 --window 90 \
        --variant epochs=20,crop_bl=1.6 --variant epochs=60,crop_bl=1.2

``<episode dir>`` is one episode of ``benchmarks/bench_tracking.py --work <dir>`` (it holds
``s<style>_n<N>_<mode>.mp4``, ``..._gt.parquet`` and ``..._reports/identity.json``). The probe
cuts crops where the rendered fish really are (so fragments, crossings and detection play no
part), trains :func:`ppgail.video.appearance.train_idnet` on ``train_crops_per_fragment`` (60)
crops per fish from frames ``[start, start + window)`` - the shape of the identity stage's
training on one global fragment - and prints, per variant of the identity options:

* ``held-out``: accuracy on the last 20 % (in time) of those crops, the stage's own measure;
* ``other frames``: accuracy on 40 crops per fish from every other frame of the episode, which
  is what assigning the rest of the video needs.

Use it on tuning looks only (benchmarks/README.md, the split).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ppgail.video.appearance import (
    extract_crops,
    headings,
    holdout_mask,
    predict_logits,
    train_idnet,
)
from ppgail.video.identity import DEFAULTS, _spaced

KEYS = ("crop_px", "crop_bl", "width", "epochs", "lr", "batch")


def _per_fish(df: pd.DataFrame, k: int) -> pd.DataFrame:
    """Up to ``k`` rows per fish, spaced in time as the identity stage spaces its crops."""
    idx = [df.index.to_numpy()[_spaced(ix, k)] for ix in df.groupby("track_id").indices.values()]
    return df.loc[np.concatenate(idx)]


def parse_variant(text: str) -> dict:
    base = {k: DEFAULTS[k] for k in KEYS}
    for part in filter(None, text.split(",")):
        key, _, val = part.partition("=")
        if key not in base:
            raise SystemExit(f"--variant {text!r}: unknown key {key!r}; expected one of {list(KEYS)}")
        base[key] = type(base[key])(float(val)) if isinstance(base[key], int) else type(base[key])(val)
    return base


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("episode", type=Path)
    ap.add_argument("--start", type=int, default=100)
    ap.add_argument("--window", type=int, default=90)
    ap.add_argument("--variant", action="append", default=[], help="k=v,... over the identity defaults")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    variants = [parse_variant(t) for t in (a.variant or [""])]
    torch.set_num_threads(a.threads)
    stems = sorted(a.episode.glob("*_gt.parquet"))
    if not stems:
        raise SystemExit(f"{a.episode}: no *_gt.parquet (expected a bench_tracking.py --work episode dir)")
    stem = str(stems[0])[: -len("_gt.parquet")]
    gt = pd.read_parquet(stem + "_gt.parquet")
    rep = json.loads(Path(stem + "_reports/identity.json").read_text())["recordings"]
    bl = float(next(iter(rep.values()))["body_length_px"])
    prey = gt[gt["role"].astype(str) == "prey"].sort_values(["track_id", "frame"]).reset_index(drop=True)
    prey = prey.assign(angle=headings(prey))
    ids = {k: i for i, k in enumerate(sorted(prey["track_id"].unique()))}
    inside = (prey["frame"] >= a.start) & (prey["frame"] < a.start + a.window)
    if not inside.any() or (~inside).sum() == 0:
        raise SystemExit(f"frames [{a.start}, {a.start + a.window}) must lie inside the episode "
                         f"(frames {prey['frame'].min()}-{prey['frame'].max()}) and leave some outside")
    tr = _per_fish(prey[inside], int(DEFAULTS["train_crops_per_fragment"]))
    te = _per_fish(prey[~inside], 40)
    y, yt = tr["track_id"].map(ids).to_numpy(), te["track_id"].map(ids).to_numpy()
    held = holdout_mask(y, tr["frame"].to_numpy(), float(DEFAULTS["holdout"]))
    for v in variants:
        t0 = time.perf_counter()
        ctr = extract_crops(stem + ".mp4", tr, bl, int(v["crop_px"]), float(v["crop_bl"]))
        cte = extract_crops(stem + ".mp4", te, bl, int(v["crop_px"]), float(v["crop_bl"]))
        g = torch.Generator().manual_seed(0)
        m = train_idnet(ctr[~held], y[~held], len(ids), g, epochs=int(v["epochs"]), batch=int(v["batch"]),
                        lr=float(v["lr"]), width=int(v["width"]))
        acc_h = float((predict_logits(m, ctr[held]).argmax(1) == y[held]).mean())
        acc_t = float((predict_logits(m, cte).argmax(1) == yt).mean())
        print(f"{v}: held-out {acc_h:.3f}, other frames {acc_t:.3f} (chance {1 / len(ids):.3f}; "
              f"{time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
