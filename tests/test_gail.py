"""The GAIL loop (Algorithm 1) on the tiny config: curves, resume, NaN stop, both roles."""

import pytest
import torch

from ppgail.config import compose
from ppgail.train import gail


def _history(cfg, run_id, key):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=cfg.paths.mlflow_uri)
    return sorted(m.step for m in client.get_metric_history(run_id, key))


@pytest.mark.slow
def test_resume_after_kill_logs_every_generation_once(tmp_path):
    ov = ["debug=tiny", "train.num_generations=5", "train.checkpoint_every=2", "train.performance_eval=1"]
    cfg = compose(ov, root=tmp_path)

    class Killed(Exception):
        pass

    def kill(trainer, metrics):
        if trainer.generation == 3:  # generation 2 done, checkpoint written after generation 1
            raise Killed

    with pytest.raises(Killed):
        gail.run(cfg, callback=kill)
    first_id = gail._load(gail.run_dir(cfg) / "last.pt")["state"]["run_id"]
    assert _history(cfg, first_id, "perf/gen_seconds") == [0, 1]  # only what the checkpoint holds

    summary = gail.run(compose([*ov, "resume=true"], root=tmp_path))
    assert summary.run_id == first_id and summary.generations == 5
    for key in ("perf/gen_seconds", "eval/prey/sinkhorn", "eval/prey/mmd", "critic/prey/gap",
                "es/prey/pin/step_norm", "es/prey/an/reward_diff_std", "rollout/polarization"):
        assert _history(cfg, first_id, key) == [0, 1, 2, 3, 4], key
    assert _history(cfg, first_id, "baseline/prey/sinkhorn_mean") == [0]


def test_nan_stops_the_run_and_keeps_the_last_good_checkpoint(make_cfg):
    cfg = make_cfg("train.num_generations=5", "train.checkpoint_every=2")

    def poison(trainer, metrics):
        if trainer.generation == 3:
            for p in trainer.critics["prey"].parameters():
                p.data.fill_(float("nan"))

    with pytest.raises(gail.NonFiniteError, match=r"non-finite .* at generation 3.*last good checkpoint"):
        gail.run(cfg, callback=poison)
    ck = gail._load(gail.run_dir(cfg) / "last.pt")["state"]
    assert ck["generation"] == 2
    assert all(torch.isfinite(v).all() for v in ck["critics"]["prey"].values())


def test_predator_prey_joint_shaped_bc_ema(make_cfg):
    cfg = make_cfg(
        "expert=couzin_predator_prey", "discriminator=joint", "reward=shaped",
        "stabiliser=[bc_pretrain,ema,es_clip]", "stabiliser.ema.start=1", "stabiliser.ema.every=1",
        "train.num_generations=3",
    )
    device = torch.device("cpu")
    ds = gail.ensure_expert(cfg, device)
    tr = gail.GailTrainer(cfg, ds, gail.ensure_encoders(cfg, ds, device), device)
    assr = {r: tr.policies[r].get_flat("pin").clone() for r in tr.roles}
    tr.baseline = tr.compute_baseline()
    seen = {}
    for g in range(3):
        tr.generation = g
        seen.update(tr.generation_step())
    assert set(tr.roles) == {"predator", "prey"} and tr.critic_keys == ("joint",)
    for r in tr.roles:
        assert not torch.equal(assr[r], tr.policies[r].get_flat("pin"))  # both sides trained
        for m in ("pin", "an"):
            assert seen[f"es/{r}/{m}/step_norm"] <= tr.stab.clip_alpha * float(tr.es[f"{r}/{m}"].theta.norm()) * 1.01 + 1e-6
        assert f"eval/{r}/sinkhorn" in seen
    assert "critic/joint/gap" in seen and seen["ema/active"] == 1.0
    assert "rollout/escape_alignment" in seen
    # the EMA holds an average, not the online weights
    assert not torch.equal(tr.emas["prey"].ema_model.get_flat("pin"), tr.policies["prey"].get_flat("pin"))
    # control: with sigma > 0 but a zero ES learning rate the policies stay where they were, so
    # the change above is the ES update, not perturbation noise left in the weights
    still = make_cfg("expert=couzin_predator_prey", "discriminator=joint", "reward=shaped",
                     "stabiliser=[es_clip]", "es.prey.lr=0", "es.predator.lr=0")
    tr0 = gail.GailTrainer(still, ds, gail.ensure_encoders(still, ds, device), device)
    start = {r: tr0.policies[r].get_flat("pin").clone() for r in tr0.roles}
    tr0.baseline = tr0.compute_baseline()
    for g in range(2):
        tr0.generation = g
        tr0.generation_step()
    for r in tr0.roles:
        assert float(tr0.es[f"{r}/pin"].sigma) > 0
        assert torch.equal(start[r], tr0.policies[r].get_flat("pin")), r


def test_prey_only_trains_only_prey_and_per_role_is_default(make_cfg):
    cfg = make_cfg("train.num_generations=2")
    assert cfg.discriminator.mode == "per_role"
    s = gail.run(cfg)
    assert set(s.baseline) == {"prey"} and set(s.best) == {"prey"}
    assert (gail.run_dir(cfg) / "best.pt").exists() and (gail.run_dir(cfg) / "summary.json").exists()
    with pytest.raises(ValueError, match="joint needs a predator-prey expert"):
        gail.run(make_cfg("discriminator=joint", "train.num_generations=1"))
