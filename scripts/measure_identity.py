"""Identity figures on rendered episodes: tracking with and without the identity stage.

    PYTHONPATH=src python scripts/measure_identity.py --seeds 0 1 2 --frames 300 --threads 2

Per seed: the render stage's demo scene (Couzin predator-prey, 32 prey + 1 predator at 1080^2;
outside the timing), in two looks - ``differ``: each prey's darkness scaled by its own factor
(U(0.55, 1.0), drawn from the seed; post-processed with tests/identity_helpers.shade_fish, as
the renderer has no per-fish looks yet) and ``identical`` (the renderer's look) - then threshold
detection, DeepSORT, cleaning (timed), and the identity stage (timed). Prints IDF1, MOTA, ID
switches, identities produced and frames per second of each, as a markdown table.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", type=int, default=1080)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--looks", nargs="+", default=["differ", "identical"])
    ap.add_argument("--n-prey-given", action="store_true", help="pass identity.n_prey (else estimated)")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import cv2
    import numpy as np
    import pandas as pd
    import torch
    from omegaconf import OmegaConf

    sys.path.insert(0, str(ROOT / "tests"))
    from identity_helpers import shade_fish

    from ppgail.config import compose
    from ppgail.seeding import numpy_rng
    from ppgail.stages.render import demo_scene
    from ppgail.video.clean import clean_tracks
    from ppgail.video.deepsort import track_recording
    from ppgail.video.detect import detect_video
    from ppgail.video.evaluate import evaluate_tracks
    from ppgail.video.identity import identify_recording
    from ppgail.video.render import render_video

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            cfg = compose(["tracker=none", f"seed={seed}", f"video.render.width={args.size}",
                           f"video.render.height={args.size}", f"video.demo.frames={args.frames}"], root=tmp)
            scene, style, _ = demo_scene(cfg, seed, f"s{seed}", torch.device("cpu"))
            video = Path(tmp) / f"s{seed}.mp4"
            gtp = Path(tmp) / f"s{seed}_gt.parquet"
            render_video(scene, video, style, gt_path=gtp, progress=False)
            gt = pd.read_parquet(gtp)
            bl = style.prey_length_px
            prey_ids = sorted(gt.loc[gt["role"] == "prey", "track_id"].unique())
            rng = numpy_rng(seed, "measure_identity.shades")
            shades = {int(i): float(f) for i, f in zip(prey_ids, rng.uniform(0.55, 1.0, len(prey_ids)), strict=True)}
            for look in args.looks:
                v = shade_fish(video, gtp, shades, 0.7 * bl) if look == "differ" else video
                mot = OmegaConf.to_container(cfg.mot, resolve=True)
                clean = OmegaConf.to_container(cfg.video.clean, resolve=True)
                dopts = OmegaConf.to_container(cfg.detector, resolve=True)
                t0 = time.perf_counter()
                det, meta = detect_video(v, dopts, recording=f"s{seed}", progress=False)
                t1 = time.perf_counter()
                tr, _ = track_recording(det, mot, n_frames=args.frames, progress=False)
                body = float(np.nanmedian(det.loc[det["class"] == "prey", "length"]))
                raw, _, _ = clean_tracks(tr, clean, body_length=body)
                t2 = time.perf_counter()
                opts = OmegaConf.to_container(cfg.identity, resolve=True)
                if args.n_prey_given:
                    opts["n_prey"] = len(prey_ids)
                out, rep = identify_recording(raw, v, opts, seed, body, args.frames)
                t3 = time.perf_counter()
                for name, tab in (("tracker", raw), ("tracker+identify", out)):
                    e = evaluate_tracks(tab, gt.assign(recording=f"s{seed}"), threshold=bl)["mean"]["prey"]
                    rows.append({"seed": seed, "look": look, "tracks": name, "idf1": e["idf1"], "mota": e["mota"],
                                 "switches": int(e["num_switches"]), "count_mae": e["count_mae"],
                                 "identities": int(tab.loc[tab["role"].astype(str) == "prey", "track_id"].nunique()),
                                 "fps_detect_track": args.frames / (t2 - t0),
                                 "fps_identify": args.frames / (t3 - t2) if name != "tracker" else float("nan"),
                                 "fps_chain": args.frames / ((t3 if name != "tracker" else t2) - t0),
                                 "heldout_acc": rep["model"].get("heldout_accuracy") if name != "tracker" else None,
                                 "mode": rep["model"]["mode"] if name != "tracker" else "",
                                 "n_prey": rep["n_prey"], "detect_s": t1 - t0})
                print(rows[-2], rows[-1], flush=True)
    df = pd.DataFrame(rows)
    print(f"\n{len(prey_ids)} prey + 1 predator, {args.size}^2, {args.frames} frames, {args.threads} threads\n")
    cols = ["seed", "look", "tracks", "idf1", "mota", "switches", "count_mae", "identities", "n_prey",
            "heldout_acc", "mode", "fps_identify", "fps_chain"]
    print(df[cols].to_markdown(index=False, floatfmt=".3f"))
    print()
    print(df.groupby(["look", "tracks"])[["idf1", "mota", "switches", "identities", "fps_chain"]]
          .agg(["mean", "min"]).to_markdown(floatfmt=".3f"))


if __name__ == "__main__":
    main()
