"""Stage ``simulate``: Couzin expert trajectories -> the tracks table (thesis §5.1-5.2).

    python -m ppgail.stages.simulate expert=couzin_prey
    python -m ppgail.stages.simulate expert=couzin_predator_prey seed=3 expert.episodes=32

Runs ``expert.episodes`` worlds of the Couzin model (``ppgail.sim.couzin``) in one batch for
``expert.max_steps`` steps (``max_steps + 1`` frames, after ``expert.warmup_steps`` unrecorded
steps) with the arena of ``cfg.env`` (appendix C tables 3-4: 50 x 50, speed 5, step 0.5,
max turn 0.25), seeded by ``cfg.seed``. Writes

* ``paths.tracks``: the tracks table (one recording per episode; metadata fps = 1/step_size,
  dt = step_size, width, height, source "couzin", units "arena"), atomically;
* ``paths.reports/swarm_metrics.png``: the swarm metrics of §6.1 over time (mean ± sd over
  episodes) and ``swarm_metrics.json`` (their means).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import hydra
import numpy as np
import pandas as pd
import torch
from omegaconf import DictConfig

from ppgail.cli import user_errors
from ppgail.config import CONF_DIR, setup_job, to_container
from ppgail.data.fingerprint import expected
from ppgail.data.schema import atomic_path, make_recording_meta, write_tracks
from ppgail.metrics.labels import metric_labels
from ppgail.metrics.swarm import swarm_metrics
from ppgail.seeding import generator
from ppgail.sim.arena import Arena, ArenaState, Rollout, check_positive
from ppgail.sim.couzin import CouzinModel

METRIC_LABELS = metric_labels("arena units")  # the one label table (ppgail.metrics.labels)


@dataclass
class SimulateResult:
    tracks: Path
    figure: Path
    summary: Path
    metrics: dict[str, float]
    n_frames: int
    n_recordings: int


def recording_names(name: str, episodes: int) -> list[str]:
    return [f"{name}_{e:03d}" for e in range(episodes)]


def tracks_table(ro: Rollout, names: list[str], n_predators: int) -> pd.DataFrame:
    """Long tracks table of a rollout ``pos [E, T, A, 2]`` (track_id = agent index)."""
    pos = ro.pos.detach().cpu().numpy()
    present = ro.present.detach().cpu().numpy()
    e, t, a, _ = pos.shape
    ee, tt, aa = np.meshgrid(np.arange(e), np.arange(t), np.arange(a), indexing="ij")
    keep = present.reshape(-1)
    roles = np.where(aa.reshape(-1) < n_predators, "predator", "prey")
    df = pd.DataFrame(
        {
            "recording": np.asarray(names, dtype=object)[ee.reshape(-1)],
            "frame": tt.reshape(-1).astype(np.int64),
            "track_id": aa.reshape(-1).astype(np.int64),
            "role": roles,
            "x": pos[..., 0].reshape(-1).astype(np.float32),
            "y": pos[..., 1].reshape(-1).astype(np.float32),
            "confidence": np.float32("nan"),
        }
    )
    return df[keep].reset_index(drop=True)


def plot_metrics(series: dict[str, torch.Tensor], dt: float, path: Path, title: str) -> Path:
    """Mean ± sd over episodes of each metric ``[E, T]`` against time; PNG written atomically."""
    from ppgail.env_setup import configure_environment

    configure_environment()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    sns.set_theme(style="whitegrid", context="notebook")
    names = list(series)
    ncol = 2 if len(names) <= 4 else 3
    nrow = -(-len(names) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.2 * nrow), squeeze=False)
    palette = sns.color_palette()
    for k, (ax, name) in enumerate(zip(axes.flat, names, strict=False)):
        v = series[name].detach().cpu().double()
        mean = torch.nanmean(v, 0).numpy()
        sd = torch.sqrt(torch.nanmean((v - torch.nanmean(v, 0)) ** 2, 0)).numpy()
        t = np.arange(v.shape[1]) * dt
        col = palette[k % len(palette)]
        ax.plot(t, mean, color=col, lw=1.5, label="mean over episodes")
        ax.fill_between(t, mean - sd, mean + sd, color=col, alpha=0.25, lw=0, label="± 1 sd")
        head, ylab = METRIC_LABELS.get(name, (name, name))
        ax.set_title(head)
        ax.set_xlabel("time (frame x step size)")
        ax.set_ylabel(ylab)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    axes.flat[0].legend(loc="best", fontsize="small")
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def simulate_expert(cfg: DictConfig, device: torch.device) -> tuple[Rollout, CouzinModel]:
    """The Couzin rollout of ``cfg.expert`` in ``cfg.env``: ``pos [E, max_steps+1, A, 2]``."""
    ex = cfg.expert
    if str(ex.get("source")) != "couzin" or ex.get("couzin") is None:
        raise ValueError(
            f"the simulate stage needs a Couzin expert (expert=couzin_prey or "
            f"expert=couzin_predator_prey), got expert={ex.get('name')!r} (source={ex.get('source')!r})"
        )
    episodes = int(ex.episodes)
    steps = int(ex.max_steps)
    warmup = int(ex.get("warmup_steps", 0) or 0)
    if episodes < 1 or steps < 1 or warmup < 0:
        raise ValueError(
            f"expert.episodes and expert.max_steps must be >= 1 and expert.warmup_steps >= 0, "
            f"got {episodes}, {steps}, {warmup}"
        )
    # the arena checks env.* (positive sizes, speeds, step, max turn) with the field names
    Arena.from_cfg(cfg.env, int(ex.n_prey), int(ex.n_predators), device)
    model = CouzinModel.from_cfg(ex, cfg.env, device=device)
    if model.turn_rate > float(cfg.env.max_turn) + 1e-9:
        raise ValueError(
            f"expert.couzin.turn_rate ({model.turn_rate}) exceeds env.max_turn "
            f"({cfg.env.max_turn}): expert turns would not be representable as actions in [0, 1]"
        )
    if str(ex.couzin.get("init", "square")) != "square":
        raise ValueError(f"expert.couzin.init must be 'square', got {ex.couzin.init!r}")
    side = check_positive("expert.couzin.init_side", ex.couzin.init_side)
    g = generator(int(cfg.seed), f"simulate/{ex.name}", device)
    state = model.initial_state((episodes,), side=side, generator=g)
    if warmup:
        ro = model.simulate(state, warmup, g, progress=True)
        state = ArenaState(ro.pos[:, -1], ro.heading[:, -1], ro.present[:, -1])
    return model.simulate(state, steps, g, progress=True), model


def run(cfg: DictConfig) -> SimulateResult:
    """Simulate the Couzin expert of ``cfg.expert``; write tracks, the metrics PNG and JSON."""
    device = setup_job(cfg)
    from ppgail.tracking import make_tracker

    ro, model = simulate_expert(cfg, device)
    ex, env = cfg.expert, cfg.env
    names = recording_names(str(ex.name), int(ex.episodes))
    dt = float(env.step_size)
    meta = make_recording_meta(
        fps=1.0 / dt, dt=dt, width=float(env.width), height=float(env.height),
        source="couzin", units="arena",
    )
    df = tracks_table(ro, names, model.n_predators)
    extra = {"simulation": {"expert": to_container(cfg)["expert"], "env": to_container(cfg)["env"],
                            "seed": int(cfg.seed), "n_predators": model.n_predators,
                            "n_prey": model.n_prey},
             "fingerprint": expected(cfg, "tracks").to_dict()}
    tracks = write_tracks(df, Path(cfg.paths.tracks), {n: meta for n in names}, extra=extra)

    series = swarm_metrics(ro.pos, ro.heading, ro.present, model.n_predators)
    summary = {k: float(torch.nanmean(v.double())) for k, v in series.items()}
    reports = Path(cfg.paths.reports)
    fig_path = plot_metrics(
        series, dt, reports / "swarm_metrics.png",
        f"{ex.name}: {int(ex.episodes)} episodes x {int(ex.max_steps)} steps "
        f"({model.n_predators} predator(s), {model.n_prey} prey)",
    )
    summary_path = reports / "swarm_metrics.json"
    with atomic_path(summary_path) as tmp:
        tmp.write_text(json.dumps({"expert": str(ex.name), "mean": summary}, indent=2))

    tracker = make_tracker(cfg)
    with tracker.start_run(cfg, stage="simulate"):
        tracker.log_metrics({f"sim/{k}": v for k, v in summary.items()})
        tracker.log_artifact(fig_path)
        tracker.log_artifact(summary_path)
    return SimulateResult(
        tracks=tracks, figure=fig_path, summary=summary_path, metrics=summary,
        n_frames=int(ro.pos.shape[1]), n_recordings=len(names),
    )


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
@user_errors
def main(cfg: DictConfig) -> None:
    res = run(cfg)
    print(f"tracks: {res.tracks} ({res.n_recordings} recordings x {res.n_frames} frames)")
    print(f"swarm metrics: {res.figure}")
    for k, v in res.metrics.items():
        print(f"  {k:24s} {v:8.3f}")


if __name__ == "__main__":
    main()
