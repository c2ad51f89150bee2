"""`python train.py` end to end (one subprocess multirun) and the video expert with shaped rewards."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ppgail.data.schema import make_recording_meta, write_tracks
from ppgail.stages import gail

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_train_py_multirun_logs_the_four_curves(tmp_path):
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", MLFLOW_DISABLE_TELEMETRY="true")
    cmd = [sys.executable, "train.py", "-m", "debug=tiny", f"paths.root={tmp_path}",
           "lever=none", "trainer=es", "stabiliser=[ema],[ema,es_clip]", "train.num_generations=2"]
    out = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "expert band" in out.stdout and "make ui" in out.stdout

    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path}/outputs/mlflow.db")
    exp = client.get_experiment_by_name("ppgail")
    runs = [r for r in client.search_runs([exp.experiment_id]) if r.data.tags.get("stage") == "gail"]
    assert len(runs) == 2 and len({r.info.run_id for r in runs}) == 2
    assert {r.data.tags["stabilisers"] for r in runs} == {"ema", "ema,es_clip"}
    assert len({r.data.tags["sweep"] for r in runs}) == 1
    for r in runs:
        assert r.info.status == "FINISHED"
        for key in ("eval/prey/mmd", "eval/prey/sinkhorn", "critic/prey/gap", "es/prey/pin/step_norm"):
            steps = [m.step for m in client.get_metric_history(r.info.run_id, key)]
            assert steps == [0, 1], (key, steps)
        assert "baseline/prey/sinkhorn_mean" in r.data.metrics


def _video_tracks(path: Path, n_prey: int = 6, frames: int = 40, seed: int = 0) -> None:
    """A tiny hand-made 'video' tracks table: 1 predator chasing a loose school, pixels."""
    rng = np.random.default_rng(seed)
    rows = []
    for rec in ("clip_a", "clip_b"):
        centre = np.array([1000.0, 1000.0])
        heading = rng.uniform(-np.pi, np.pi, n_prey)
        pos = centre + rng.normal(0, 60, (n_prey, 2))
        pred = centre + np.array([-300.0, 0.0])
        for f in range(frames):
            heading += rng.normal(0, 0.08, n_prey)
            pos += 8.0 * np.stack([np.cos(heading), np.sin(heading)], 1)
            d = pos.mean(0) - pred
            pred += 9.0 * d / (np.linalg.norm(d) + 1e-9)
            rows.append((rec, f, 0, "predator", *pred))
            for i in range(n_prey):
                rows.append((rec, f, i + 1, "prey", *pos[i]))
    df = pd.DataFrame(rows, columns=["recording", "frame", "track_id", "role", "x", "y"])
    df["confidence"] = np.float32(0.9)
    meta = make_recording_meta(fps=30.0, dt=1.0, width=2160.0, height=2160.0, source="video", units="px")
    write_tracks(df, path, recordings={"clip_a": meta, "clip_b": meta})


def test_video_expert_with_shaped_reward(make_cfg):
    cfg = make_cfg("expert=video", "reward=shaped", "train.num_generations=2")
    _video_tracks(Path(cfg.expert.tracks))
    s = gail.run(cfg)
    assert set(s.in_band) == {"predator", "prey"} and s.generations == 2
    assert all(np.isfinite(s.final[f"final/last/{r}/sinkhorn_mean"]) for r in ("predator", "prey"))


def test_experiments_reproduce_appendix_c_and_ablations_tag_the_sweep():
    from ppgail.config import active_stabilisers, compose

    t3 = compose(["experiment=thesis_prey_only"])
    assert (t3.expert.name, t3.train.num_generations, t3.es.num_perturbations) == ("couzin_prey", 3000, 64)
    assert (t3.es.prey.lr, t3.es.prey.sigma, t3.train.pert_steps, t3.train.init_steps) == (5e-4, 0.1, 100, 500)
    assert dict(t3.critic.prey) == {"lr": 5e-4, "lambda_gp": 5.0, "noise": 0.005, "balance": 2}
    assert "bc_pretrain" not in active_stabilisers(t3) and t3.reward.mode == "mean"
    t4 = compose(["experiment=thesis_couzin_predator_prey"])
    assert (t4.es.prey.lr, t4.es.predator.lr, t4.es.predator.sigma) == (2e-4, 1e-4, 0.08)
    # the expert's chase default (ES from BC, BC loss kept, per-role BC epochs) is not the thesis'
    assert (t4.lever_name, t4.train.bc_weight, t4.bc.max_epochs) == ("none", 0.0, 500)
    assert "bc_pretrain" not in active_stabilisers(t4)
    chase = compose(["expert=couzin_predator_prey", "lever=chase"])  # the default of sessions 15-30
    assert (chase.lever_name, chase.train.bc_weight) == ("chase", 10.0)
    assert "bc_pretrain" in active_stabilisers(chase)
    assert dict(chase.bc.max_epochs) == {"predator": 500, "prey": 30}
    # PPO for both roles (session 15); the thesis experiment keeps ES for both
    assert (chase.trainer.name, chase.trainer.get("roles"), chase.trainer.bc_weight) == ("ppo", None, 1.0)
    assert dict(chase.trainer.max_transitions) == {"prey": 8192} and chase.trainer.world_steps == 192
    assert (chase.train.init_steps, chase.train.init_episodes, chase.train.time_budget_s) == (200, 4, 1200)
    assert chase.train.long_eval.every == 10 and dict(chase.critic.input) == {"predator": "features", "prey": "embedding"}
    # polar neighbour rows (session 18): lever=chase and every thesis experiment keep the rows of eq. 2-4
    assert chase.policy.inputs == "raw"
    assert compose(["expert=couzin_predator_prey", "policy.inputs=polar"]).policy.inputs == "polar"
    old = compose(["expert=couzin_predator_prey", "trainer=ppo_predator", "lever=bc_kept"])
    assert list(old.trainer.roles) == ["predator"] and old.train.init_steps == 50
    assert t4.trainer.name == "es" and t4.trainer.get("roles") is None
    assert compose(["expert=couzin_predator_prey", "lever=none"]).train.bc_weight == 0.0
    assert dict(t4.critic.predator) == {"lr": 2e-4, "lambda_gp": 10.0, "noise": 0.005, "balance": 2}
    t5 = compose(["experiment=thesis_video"])
    assert {t.policy.inputs for t in (t3, t4, t5)} == {"raw"}
    assert {t.policy.squash for t in (t3, t4, t5, chase)} == {"sigmoid"}  # eq. 7's squash
    # §4.1.2: one set of widths for both roles
    assert {tuple(t.policy.hidden_by_role.values()) for t in (t3, t4, t5, chase)} == {(None, None)}
    assert {t.train.start_scale for t in (t3, t4, t5)} == {None}  # BC's noise as the thesis leaves it
    assert {t.bc.turn_wait for t in (t3, t4, t5)} == {0}  # the thesis' BC stops where it stops
    assert dict(chase.bc.turn_wait) == {"prey": 30}
    # lever=chase_noise, the predator-prey default since session 31 (it was experiment=chase_noise,
    # session 21, which is now its alias): lever=chase plus polar rows, both noises set, a KL anchor
    # to that start, the predator's minibatches and 600 s; everything else stays lever=chase's
    cn = compose(["expert=couzin_predator_prey"])
    assert (cn.expert.name, cn.lever_name, cn.trainer.name, cn.policy.inputs) == (
        "couzin_predator_prey", "chase_noise", "ppo", "polar")
    alias = compose(["experiment=chase_noise"])
    assert {k: alias[k] for k in alias if k != "hydra"} == {k: cn[k] for k in cn if k != "hydra"}
    assert (cn.train.init_steps, cn.train.init_episodes, cn.trainer.world_steps, cn.train.snapshot_every) == (
        200, 4, 192, 2)
    assert dict(cn.critic.input) == dict(chase.critic.input) and cn.trainer.bc_weight == chase.trainer.bc_weight
    assert dict(cn.train.start_scale) == {"predator": 0.5, "prey": 1.0}
    assert dict(cn.trainer.anchor_kl) == {"predator": 1.0, "prey": 1.0} and cn.train.time_budget_s == 600
    # session 27: 8 predator minibatches per PPO epoch (its 2048 transitions); the default keeps one
    assert dict(cn.trainer.minibatch) == {"predator": 256, "prey": 2048} and chase.trainer.minibatch == 2048
    assert compose(["experiment=chase_noise", "trainer.minibatch=2048"]).trainer.minibatch == 2048  # the control
    assert dict(cn.bc.attack_share) == {"prey": 0.5} and dict(cn.bc.turn_wait) == {"prey": 30}
    assert dict(cn.bc.attack_warmup) == {"prey": 20} and cn.bc.attack_warmup_share == 0.9
    assert {t.bc.attack_warmup for t in (t3, t4, t5)} == {None}  # not in the thesis' BC
    assert (t5.expert.name, t5.train.num_generations, t5.env.width, t5.env.max_turn) == ("video", 4000, 2160.0, 0.314)
    assert t5.critic.predator.lr == 1e-4 and "bc_pretrain" in active_stabilisers(t5)
    for name, missing in (("no_ema", "ema"), ("no_es_clip", "es_clip"), ("no_disc_noise", "disc_noise")):
        c = compose([f"ablation={name}"])
        assert missing not in active_stabilisers(c) and c.sweep == "ablation"
    assert active_stabilisers(compose(["ablation=none"])) == []


def test_the_prey_only_default_is_bc_then_ppo_and_the_thesis_keeps_es():
    """Session 30: `python train.py` trains BC (polar rows, 30 epochs), then PPO from it with a KL
    anchor for 210 s (lever=prey); the thesis experiment, the sanity check and the stabiliser
    ablations stay ES from random policies (Algorithm 1), whatever the expert's default."""
    from ppgail.config import active_stabilisers, compose

    d = compose([])
    assert (d.expert.name, d.lever_name, d.trainer.name, d.policy.inputs) == ("couzin_prey", "prey", "ppo", "polar")
    assert "bc_pretrain" in active_stabilisers(d) and d.bc.max_epochs == 30
    assert dict(d.train.start_scale) == {"prey": 1.0} and dict(d.trainer.anchor_kl) == {"prey": 1.0}
    assert (d.train.time_budget_s, d.train.deadline_s, d.train.snapshot_every, d.trainer.bc_weight) == (210, 720, 2, 1.0)
    assert (d.train.init_steps, d.train.init_episodes, d.trainer.world_steps) == (200, 4, 192)  # lever=chase's
    old = compose(["lever=none", "trainer=es"])  # sessions 1-29's default
    assert (old.policy.inputs, old.train.start_scale, old.train.time_budget_s, old.train.bc_weight) == (
        "raw", None, None, 0.0)
    assert "bc_pretrain" not in active_stabilisers(old)
    for ov in (["experiment=thesis_prey_only"], ["experiment=sanity_straight"],
               *([f"ablation={a}"] for a in ("full", "none", "no_ema", "with_bc_pretrain")),
               ["ablation=full", "expert=couzin_predator_prey"]):
        c = compose(ov)
        assert (c.lever_name, c.trainer.name, c.policy.inputs, c.train.start_scale) == (
            "none", "es", "raw", None), ov
    assert "bc_pretrain" in active_stabilisers(compose(["ablation=with_bc_pretrain"]))
