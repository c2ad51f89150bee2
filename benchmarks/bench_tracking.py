"""Tracking generalisation: detect + track (+ identify) on rendered looks nobody tuned for.

    PYTHONPATH=src python benchmarks/bench_tracking.py                       # the full benchmark
    PYTHONPATH=src python benchmarks/bench_tracking.py --held-out 2 --densities 8 32 \\
        --frames 60 --size 540 --tune-seeds 1000                              # a reduced run
    PYTHONPATH=src python benchmarks/bench_tracking.py --identify            # + ppgail.stages.identify
    PYTHONPATH=src python benchmarks/bench_tracking.py --tune-only --tune-seeds 1000 1012 \
        --densities 32 --frames 40 --work <dir>                             # tuning seeds only, files kept

Each episode renders a Couzin predator-prey simulation (``ppgail.stages.render.demo_scene``:
1 predator + N prey) in the look drawn from one **style seed** (``video.render.style``) and one
appearance mode (``identical`` / ``individual``), then runs the project's own stages on it:
``ppgail.stages.detect.run`` -> ``ppgail.stages.track.run`` -> (``--identify`` and the module
importable) ``ppgail.stages.identify.run`` -> ``ppgail.stages.track_eval.run``. Prey metrics:
IDF1, MOTA, count MAE, ID switches, identities produced vs the true count, and frames per
second of the chain (detect + track [+ identify]; rendering and evaluation excluded).

**The number of prey.** By default (``--count known``) the identity stage, which the track
stage runs inline, is told the true number of prey (``identity.n_prey``), as an experimenter
who put the fish in the tank knows it: the output then holds at most N prey identities, and
detections beyond N in a frame are left unassigned and counted per episode
(``unassigned_rows``, ``frames_over_n``, from the identity report). ``--count estimated``
leaves ``identity.n_prey`` unset, so N is the modal number of detections per frame (the
setting of the runs before 2026-12-15 in benchmarks/README.md).

**Split** (benchmarks/README.md): style seeds ``TUNE_SEEDS`` (1000-1005) are the only ones
any setting may be chosen on; ``--tune-grid`` tries each config override set of ``GRID`` on
them and keeps the best mean prey IDF1. Style seeds 1006-1017 are tuning seeds too (added
for the under-count diagnosis, benchmarks/README.md; pass them with ``--tune-seeds``), and
``--tune-only`` runs only the tuning seeds. The held-out seeds (2000-2011, ``--held-out`` of
them) are otherwise run once with that setting and reported: mean and worst episode per
density and appearance mode. Episode seeds (the simulation) are the style seed, so two held-out
episodes never share a simulation either.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

TUNE_SEEDS = list(range(1000, 1006))
HELD_OUT_SEEDS = list(range(2000, 2012))
GRID = [  # override sets tried on the tuning seeds with --tune-grid (the first is the default)
    [],
    ["detector.threshold_fraction=0.4"],
    ["video.clean.link_dist_bl=1.0"],
]


def episode(style_seed: int, n_prey: int, appearance: str, frames: int, size: int, work: Path,
            overrides: list[str] = (), identify: bool = False, threads: int = 2,
            known_count: bool = True) -> dict:
    """One rendered episode through the chain; returns its prey metrics and timings.
    ``known_count``: the identity stage is given the true number of prey (``identity.n_prey``)."""
    import torch

    from ppgail.config import compose
    from ppgail.stages import detect, track, track_eval
    from ppgail.stages.render import demo_scene
    from ppgail.video.render import render_video

    work.mkdir(parents=True, exist_ok=True)
    name = f"s{style_seed}_n{n_prey}_{appearance}"
    cfg = compose(["tracker=none", f"threads={threads}", f"paths.root={work}",
                   f"video.input={work / name}.mp4", f"video.ground_truth={work / name}_gt.parquet",
                   f"video.detections={work / name}_det.parquet", f"video.tracks={work / name}_tracks.parquet",
                   f"video.reports={work / name}_reports", f"video.demo.frames={frames}",
                   f"video.demo.n_prey={n_prey}", f"video.render.width={size}", f"video.render.height={size}",
                   f"video.render.style={style_seed}", f"video.render.appearance={appearance}",
                   "video.labels.n_frames=0", *([f"identity.n_prey={n_prey}"] if known_count else []),
                   *overrides], root=work)
    scene, style, _ = demo_scene(cfg, style_seed, name, torch.device("cpu"))
    render_video(scene, cfg.video.input, style, gt_path=cfg.video.ground_truth, progress=False)
    t0 = time.perf_counter()
    det = detect.run(cfg)
    t1 = time.perf_counter()
    trk = track.run(cfg)
    t2 = time.perf_counter()
    ident = None
    if identify:
        try:
            from ppgail.stages import identify as ident_stage
        except ImportError:
            ident = "not importable"
        else:
            ident_stage.run(cfg)
            ident = "ran"
    t3 = time.perf_counter()
    ev = track_eval.run(cfg)
    from ppgail.data.schema import read_tracks

    tracks, _ = read_tracks(cfg.video.tracks)
    prey = ev.metrics.get("prey", {})
    pred = ev.metrics.get("predator", {})
    rec = next(iter(det.recordings.values()))
    cal = json.loads((Path(cfg.video.reports) / "detect.json").read_text())
    idr = Path(cfg.identity.report)
    idrep = next(iter(json.loads(idr.read_text())["recordings"].values())) if idr.exists() else {}
    return {"style": style_seed, "n_prey": n_prey, "appearance": appearance, "frames": scene.n_frames,
            "idf1": prey.get("idf1"), "mota": prey.get("mota"), "count_mae": prey.get("count_mae"),
            "id_switches": prey.get("num_switches"), "prey_recall": prey.get("recall"),
            "prey_precision": prey.get("precision"), "predator_mota": pred.get("mota"),
            "predator_count_mae": pred.get("count_mae"), "predator_recall": pred.get("recall"),
            "identities": int(tracks.loc[tracks["role"].astype(str) == "prey", "track_id"].nunique()),
            "identity_n": idrep.get("n_prey"), "identity_n_source": idrep.get("n_prey_source"),
            "unassigned_rows": (idrep.get("unassigned") or {}).get("rows"),
            "frames_over_n": sum(b - a + 1 for a, b in idrep.get("frames_with_more_prey_than_n", [])),
            "fps": scene.n_frames / max(t3 - t0, 1e-9), "detect_s": t1 - t0, "track_s": t2 - t1,
            "identify_s": t3 - t2, "identify": ident, "prey_per_frame": rec["prey_per_frame"],
            "polarity": style.polarity, "detected_polarity": _polarity(cfg), "report": cal["detector"],
            "tracks_report": str(trk.report)}


def _polarity(cfg) -> str | None:
    from ppgail.video.detections import read_detections

    _, meta = read_detections(cfg.video.detections)
    m = next(iter(meta["recordings"].values()))
    return (m.get("calibration") or {}).get("polarity")


def summarise(rows: list[dict]) -> list[dict]:
    """Mean and worst episode (lowest IDF1 / MOTA, highest count MAE / switches) per density
    and appearance mode."""
    import numpy as np

    out = []
    for n in sorted({r["n_prey"] for r in rows}):
        for app in ("individual", "identical"):
            g = [r for r in rows if r["n_prey"] == n and r["appearance"] == app]
            if not g:
                continue
            v = {k: np.array([r[k] for r in g], float) for k in ("idf1", "mota", "count_mae", "id_switches", "fps")}
            out.append({"n_prey": n, "appearance": app, "episodes": len(g),
                        "idf1_mean": v["idf1"].mean(), "idf1_worst": v["idf1"].min(),
                        "mota_mean": v["mota"].mean(), "mota_worst": v["mota"].min(),
                        "count_mae_mean": v["count_mae"].mean(), "count_mae_worst": v["count_mae"].max(),
                        "switches_mean": v["id_switches"].mean(), "switches_worst": v["id_switches"].max(),
                        "fps_mean": v["fps"].mean(), "fps_worst": v["fps"].min(),
                        "identities_right": int(sum(r["identities"] == n for r in g)),
                        "frames_over_n": int(sum(r.get("frames_over_n") or 0 for r in g)),
                        "unassigned_rows": int(sum(r.get("unassigned_rows") or 0 for r in g)),
                        "polarity_right": int(sum(r["polarity"] == r["detected_polarity"] for r in g))})
    return out


def table(summary: list[dict]) -> str:
    head = ("| prey | appearance | episodes | IDF1 mean / worst | MOTA mean / worst | count MAE mean / worst "
            "| ID switches mean / worst | fps mean / worst | identities = N | polarity right "
            "| frames over N / unassigned rows (all episodes) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|\n")
    return head + "".join(
        f"| {s['n_prey']} | {s['appearance']} | {s['episodes']} | {s['idf1_mean']:.3f} / {s['idf1_worst']:.3f} "
        f"| {s['mota_mean']:.3f} / {s['mota_worst']:.3f} | {s['count_mae_mean']:.2f} / {s['count_mae_worst']:.2f} "
        f"| {s['switches_mean']:.1f} / {s['switches_worst']:.0f} | {s['fps_mean']:.1f} / {s['fps_worst']:.1f} "
        f"| {s['identities_right']}/{s['episodes']} | {s['polarity_right']}/{s['episodes']} "
        f"| {s['frames_over_n']} / {s['unassigned_rows']} |\n" for s in summary)


def run_split(seeds, densities, appearances, frames, size, work, overrides, identify, threads, log=print,
              known_count=True):
    rows = []
    for s in seeds:
        for n in densities:
            for app in appearances:
                r = episode(s, n, app, frames, size, work / f"{s}_{n}_{app}", overrides, identify, threads,
                            known_count)
                log(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()
                                if k not in ("report", "tracks_report")}))
                rows.append(r)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--held-out", type=int, default=12, help="how many of the 12 held-out style seeds")
    ap.add_argument("--held-out-seeds", type=int, nargs="+", default=None,
                    help="run these held-out seeds instead (a subset of HELD_OUT_SEEDS, e.g. to finish a split run)")
    ap.add_argument("--densities", type=int, nargs="+", default=[8, 32, 100])
    ap.add_argument("--appearances", nargs="+", default=["individual", "identical"])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", type=int, default=1080)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--tune-grid", action="store_true", help="choose among GRID on the tuning seeds")
    ap.add_argument("--tune-seeds", type=int, nargs="+", default=TUNE_SEEDS)
    ap.add_argument("--identify", action="store_true")
    ap.add_argument("--count", choices=["known", "estimated"], default="known",
                    help="give the identity stage the true number of prey (identity.n_prey), or let it "
                         "estimate N as the modal detection count")
    ap.add_argument("--set", nargs="+", default=[], help="config overrides for every episode, e.g. "
                    "detector=yolo detector.weights=best.pt (reported with the table)")
    ap.add_argument("--out", default=None, help="write all rows and the summary as JSON here")
    ap.add_argument("--tune-only", action="store_true",
                    help="run only the tuning seeds (--tune-seeds) with the default setting and report them; "
                         "no held-out seed is run (for diagnosis and before/after figures while tuning)")
    ap.add_argument("--work", default=None, help="keep every episode's video, detections, tracks and reports "
                    "in this folder (default: a temporary one, removed)")
    a = ap.parse_args()
    held = a.held_out_seeds or HELD_OUT_SEEDS[: a.held_out]
    if set(held) - set(HELD_OUT_SEEDS):
        raise SystemExit(f"--held-out-seeds {sorted(set(held) - set(HELD_OUT_SEEDS))} are not held-out seeds")
    bad = sorted(set(a.tune_seeds) & set(HELD_OUT_SEEDS))
    if bad:
        raise SystemExit(f"--tune-seeds {bad} are held-out seeds; tuning on them is not allowed")
    os.environ.setdefault("OMP_NUM_THREADS", str(a.threads))
    import cv2
    import torch

    torch.set_num_threads(a.threads)
    cv2.setNumThreads(a.threads)
    def report(kind: str, seeds, rows: list, **extra) -> None:
        summary = summarise(rows)
        print(f"\n{kind} style seeds {seeds}, {a.frames} frames at {a.size}^2, "
              f"setting {chosen or 'default'}, count {a.count}; "
              f"{platform.processor() or platform.machine()}, {a.threads} threads")
        print(table(summary))
        if a.out:
            Path(a.out).write_text(json.dumps({"args": vars(a), "chosen": chosen, **extra, "rows": rows,
                                               "summary": summary}, indent=1, default=str))

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(a.work or tmp)

        def run(seeds, sub: str, setting: list) -> list:
            return run_split(seeds, a.densities, a.appearances, a.frames, a.size, work / sub,
                             setting, a.identify, a.threads, known_count=a.count == "known")

        chosen = list(a.set) + GRID[0]
        if a.tune_only:
            report("tuning (only)", a.tune_seeds, run(a.tune_seeds, "tune", chosen))
            return
        tuning = []
        if a.tune_grid:
            best = -1.0
            for ov in GRID:
                rows = run(a.tune_seeds, "tune", list(a.set) + ov)
                score = sum(r["idf1"] for r in rows) / len(rows)
                tuning.append({"overrides": ov, "idf1_mean": score})
                print(f"tuning {ov}: mean prey IDF1 {score:.3f}")
                if score > best:
                    best, chosen = score, list(a.set) + ov
        rows = run(held, "held_out", chosen)
    report("held-out", held, rows, tuning=tuning)

if __name__ == "__main__":
    main()
