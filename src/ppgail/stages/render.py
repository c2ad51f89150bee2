"""Stage ``render``: a demo aquarium video from a Couzin predator-prey simulation (§3.1).

    python -m ppgail.stages.render                       # 1080^2, 900 frames, 32 prey + 1 predator
    python -m ppgail.stages.render video.render.width=2160 video.render.height=2160

Simulates one episode of ``video.demo.expert`` (default the Couzin predator-prey expert, with
that expert's own config file: arena, speeds, zones, predator; ``ppgail.sim``), maps the
arena onto the tank inside the frame, plays each simulation step over several video frames
(``video.demo.prey_speed_bl`` body lengths per frame, cubic interpolation) and renders it
(``ppgail.video.render``). Writes under ``paths.video``:

* ``demo.mp4`` (``video.input``) and ``demo_gt.parquet`` (ground-truth tracks in pixels);
* ``labels/``: YOLO-format labels of ``video.labels.n_frames`` random frames of *another*
  episode (seed + ``video.labels.seed_offset``), so a detector trained on them is evaluated on
  a video it has not seen.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from ppgail.config import CONF_DIR, setup_job
from ppgail.data.schema import atomic_path
from ppgail.video.render import (
    RenderError,
    Style,
    frames_per_step_for,
    label_frames,
    render_labels,
    render_video,
    scene_from_tracks,
)


@dataclass
class RenderResult:
    video: Path
    ground_truth: Path
    data_yaml: Path | None
    frames: int
    frames_per_step: int
    summary: dict


def expert_config(name: str, seed: int, overrides: dict | None = None) -> DictConfig:
    """``{expert, env, seed}`` of a Couzin expert from its own config files (conf/expert/<name>.yaml
    and the env its defaults list names), without touching the job's config."""
    path = CONF_DIR / "expert" / f"{name}.yaml"
    if not path.exists():
        raise RenderError(f"video.demo.expert={name!r}: no {path}")
    ex = OmegaConf.load(path)
    env_name = None
    for d in ex.pop("defaults", []) or []:
        for k, v in (d.items() if isinstance(d, DictConfig) or isinstance(d, dict) else []):
            if "env" in str(k):
                env_name = str(v)
    if env_name is None:
        raise RenderError(f"{path}: its defaults list names no env (expected `override /env@_global_.env: ...`)")
    env = OmegaConf.load(CONF_DIR / "env" / f"{env_name}.yaml")
    cfg = OmegaConf.create({"expert": ex, "env": env, "seed": int(seed)})
    for k, v in (overrides or {}).items():
        if v is not None:
            OmegaConf.update(cfg, f"expert.{k}", v)
    return cfg


def simulate_tracks(sim_cfg: DictConfig, steps: int, warmup: int, device: torch.device):
    """One episode of the Couzin expert as a tracks table (arena units) + its metadata."""
    from ppgail.data.schema import make_recording_meta
    from ppgail.stages.simulate import simulate_expert, tracks_table

    sim_cfg = sim_cfg.copy()
    sim_cfg.expert.episodes = 1
    sim_cfg.expert.max_steps = int(steps)
    sim_cfg.expert.warmup_steps = int(warmup)
    ro, model = simulate_expert(sim_cfg, device)
    df = tracks_table(ro, ["sim"], model.n_predators)
    env = sim_cfg.env
    meta = {"recordings": {"sim": make_recording_meta(
        fps=1.0 / float(env.step_size), dt=float(env.step_size), width=float(env.width),
        height=float(env.height), source="couzin", units="arena")}}
    return df, meta


def demo_scene(cfg: DictConfig, seed: int, recording: str, device: torch.device, **render_over):
    """The rendered scene of one simulated episode (and the render style, frames per step);
    ``render_over`` overrides ``video.render`` keys (e.g. ``style=<seed>``)."""
    v = cfg.video
    style = Style.from_cfg(OmegaConf.to_container(v.render, resolve=True), seed=int(seed), **render_over)
    sim_cfg = expert_config(str(v.demo.expert), seed, {"n_prey": v.demo.n_prey})
    env = sim_cfg.env
    x0, _, x1, _ = style.swim_px
    step_px = float(env.prey_speed) * float(env.step_size) * (x1 - x0) / float(env.width)
    k = frames_per_step_for(step_px, style, float(v.demo.prey_speed_bl))
    frames = int(v.demo.frames)
    if frames < 2:
        raise RenderError(f"video.demo.frames must be >= 2, got {frames}")
    steps = int(math.ceil((frames - 1) / k))
    df, meta = simulate_tracks(sim_cfg, steps, int(v.demo.warmup_steps), device)
    scene = scene_from_tracks(df, meta, style, frames_per_step=k, max_frames=frames)
    scene.recording = recording
    return scene, style, k


def write_label_set(cfg: DictConfig, seed: int, device: torch.device) -> dict:
    """YOLO labels of ``video.labels.n_frames`` random frames of other episodes (seed +
    ``seed_offset``). With ``video.labels.styles`` (a list of style seeds) the frames are shared
    out over one episode per style, each in its own randomised look (and
    ``video.labels.appearance``), so a detector trained on them has seen many looks."""
    v = cfg.video
    n_lab = int(v.labels.n_frames)
    lseed = seed + int(v.labels.seed_offset)
    styles = list(v.labels.get("styles") or [])
    if not styles:
        lscene, lstyle, _ = demo_scene(cfg, lseed, f"{v.demo.recording}_labels_s{lseed}", device)
        return render_labels(lscene, Path(v.labels.dir), lstyle, label_frames(lscene.n_frames, n_lab, lseed),
                             float(v.labels.val_fraction))
    per = max(1, n_lab // len(styles))
    app = str(v.labels.get("appearance") or v.render.get("appearance") or "identical")
    out = {"images": 0, "val_images": 0, "boxes": 0, "styles": {}}
    for i, st in enumerate(styles):
        s_i = lseed + i
        sc, style, _ = demo_scene(cfg, s_i, f"{v.demo.recording}_labels_style{int(st)}", device,
                                  style=int(st), appearance=app)
        r = render_labels(sc, Path(v.labels.dir), style, label_frames(sc.n_frames, per, s_i),
                          float(v.labels.val_fraction))
        for k in ("images", "val_images", "boxes"):
            out[k] += r[k]
        out["styles"][int(st)] = {"images": r["images"], "polarity": style.polarity}
        out["data_yaml"] = r["data_yaml"]
    return out


def run(cfg: DictConfig) -> RenderResult:
    device = setup_job(cfg)
    v = cfg.video
    out_dir = Path(cfg.paths.video)
    video = Path(v.input)
    if video.suffix.lower() != ".mp4":
        raise RenderError(f"video.input={video} must be an .mp4 path for the render stage")
    gt = Path(v.ground_truth)
    seed = int(v.demo.seed)
    scene, style, k = demo_scene(cfg, seed, str(v.demo.recording), device)
    summary = render_video(scene, video, style, gt_path=gt)
    data_yaml = None
    n_lab = int(v.labels.n_frames)
    if n_lab > 0:
        lab = write_label_set(cfg, seed, device)
        summary["labels"] = lab
        data_yaml = Path(lab["data_yaml"])
    summary.update(frames_per_step=k, expert=str(v.demo.expert), seed=seed,
                   n_prey=int((~scene.is_predator).sum()), n_predators=int(scene.is_predator.sum()))
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_dir / "render.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    return RenderResult(video=video, ground_truth=gt, data_yaml=data_yaml, frames=scene.n_frames,
                        frames_per_step=k, summary=summary)


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    res = run(cfg)
    print(f"video: {res.video} ({res.frames} frames, {res.frames_per_step} frames per simulation step)")
    print(f"ground truth: {res.ground_truth}")
    if res.data_yaml:
        print(f"YOLO labels: {res.data_yaml}")


if __name__ == "__main__":
    main()

