"""Throughput of the expert-tensor build (``ppgail.data.tensors.build``) on a video-like table.

    .venv/bin/python benchmarks/bench_tensors.py                 # 1 predator + 32 prey, 9000 frames
    .venv/bin/python benchmarks/bench_tensors.py --frames 1000   # quick check

A synthetic DeepSORT-like tracks table (px/frame, 2160 x 2160, dt = 1): prey lose their id
with probability ``--switch`` per frame (a new track id takes over after a short gap), so
the slots, the consistency rule and the masks are exercised. Prints seconds per phase,
windows per mode and the dataset size.
"""

from __future__ import annotations

import argparse
import math
import resource
import time

import numpy as np
import pandas as pd
import torch


def video_like(frames: int, n_prey: int, switch: float, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    a = 1 + n_prey
    h = rng.uniform(-math.pi, math.pi, a)
    p = rng.uniform(600, 1500, (a, 2))
    tid = np.arange(a)
    nxt = a
    gap = np.zeros(a, int)
    cols = {k: [] for k in ("frame", "track_id", "role", "x", "y")}
    for f in range(frames):
        h += rng.normal(0, 0.1, a)
        p = np.clip(p + 8 * np.stack([np.cos(h), np.sin(h)], 1), 0, 2160)
        lost = (rng.random(a) < switch) & (np.arange(a) > 0) & (gap == 0)
        gap[lost] = rng.integers(1, 5, lost.sum())
        for i in np.flatnonzero(lost):
            tid[i], nxt = nxt, nxt + 1
        vis = gap == 0
        gap = np.maximum(gap - 1, 0)
        cols["frame"].append(np.full(vis.sum(), f))
        cols["track_id"].append(tid[vis])
        cols["role"].append(np.where(np.arange(a)[vis] == 0, "predator", "prey"))
        cols["x"].append(p[vis, 0])
        cols["y"].append(p[vis, 1])
    df = pd.DataFrame({k: np.concatenate(v) for k, v in cols.items()})
    df.insert(0, "recording", "bench")
    return df


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=9000)
    ap.add_argument("--prey", type=int, default=32)
    ap.add_argument("--switch", type=float, default=0.002)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from ppgail.config import compose
    from ppgail.data.schema import make_recording_meta
    from ppgail.data.tensors import build

    t0 = time.perf_counter()
    df = video_like(args.frames, args.prey, args.switch, 0)
    t_gen = time.perf_counter() - t0
    meta = {"recordings": {"bench": make_recording_meta(fps=30, dt=1, width=2160, height=2160,
                                                        source="bench", units="px")}}
    cfg = compose(["expert=video", "tracker=none", "windows.min_present=0.8"], root="/tmp")
    t0 = time.perf_counter()
    res = build(df, meta, cfg)
    t_build = time.perf_counter() - t0
    ds = res.dataset
    mb = res.report["dataset_bytes"] / 2**20
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
    c = res.counts.set_index("length").loc[int(cfg.windows.length)]
    print(f"rows {len(df)}  tracks {df.track_id.nunique()}  frames {args.frames}  "
          f"slots {res.report['slots']['bench']}  (table generated in {t_gen:.1f} s)")
    print(f"windows T={ds.length}: strict {c['strict']}, masked {c['masked']} (stride 1); "
          f"dataset {len(ds)} windows (stride {cfg.windows.stride}), {ds.n_agents} agents")
    print(f"build {t_build:.2f} s = {len(ds) / t_build:.0f} windows/s, "
          f"{len(df) / t_build / 1e6:.2f} M rows/s; dataset {mb:.0f} MiB; peak RSS {rss:.0f} MiB; "
          f"threads {args.threads}")


if __name__ == "__main__":
    main()
