"""The GAIL loop (Algorithm 1) on the tiny config: curves, resume, NaN stop, both roles,
scored weights = saved weights, held-out verdicts."""

import math

import pytest
import torch

from ppgail.config import compose
from ppgail.stages import gail as job
from ppgail.stages import inputs
from ppgail.train import run_state
from ppgail.train.evaluation import Evaluator, sustained
from ppgail.train.gail import GailTrainer, NonFiniteError


def _history(cfg, run_id, key):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=cfg.paths.mlflow_uri)
    return sorted(m.step for m in client.get_metric_history(run_id, key))


@pytest.mark.slow
def test_resume_after_kill_logs_every_generation_once(tmp_path):
    ov = ["debug=tiny", "lever=none", "trainer=es",  # the ES curves (the prey-only default is PPO from BC)
          "train.num_generations=5", "train.checkpoint_every=2", "train.performance_eval=1"]
    cfg = compose(ov, root=tmp_path)

    class Killed(Exception):
        pass

    def kill(trainer, metrics):
        if trainer.generation == 3:  # generation 2 done, checkpoint written after generation 1
            raise Killed

    with pytest.raises(Killed):
        job.run(cfg, callback=kill)
    first_id = run_state.load(run_state.run_dir(cfg) / "last.pt")["state"]["run_id"]
    assert _history(cfg, first_id, "perf/gen_seconds") == [0, 1]  # only what the checkpoint holds

    summary = job.run(compose([*ov, "resume=true"], root=tmp_path))
    assert summary.run_id == first_id and summary.generations == 5
    for key in ("perf/gen_seconds", "eval/prey/sinkhorn", "eval/prey/mmd", "critic/prey/gap",
                "es/prey/pin/step_norm", "es/prey/an/reward_diff_std", "rollout/polarization"):
        assert _history(cfg, first_id, key) == [0, 1, 2, 3, 4], key
    assert _history(cfg, first_id, "baseline/prey/sinkhorn_mean") == [0]


def test_resumed_run_equals_uninterrupted_run(tmp_path):
    ov = ["debug=tiny", "train.num_generations=4", "train.checkpoint_every=2"]
    ref = job.run(compose([*ov, "run_name=ref"], root=tmp_path))

    def kill(trainer, metrics):
        if trainer.generation == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        job.run(compose([*ov, "run_name=cut"], root=tmp_path), callback=kill)
    res = job.run(compose([*ov, "run_name=cut", "resume=true"], root=tmp_path))
    a = run_state.load(tmp_path / "data/gail/couzin_prey/ref/last.pt")["state"]
    b = run_state.load(tmp_path / "data/gail/couzin_prey/cut/last.pt")["state"]
    for k in a["policies"]["prey"]:
        assert torch.equal(a["policies"]["prey"][k], b["policies"]["prey"][k]), k
    assert ref.final == pytest.approx(res.final, nan_ok=True)


def test_resume_without_checkpoint_names_the_run_folder(make_cfg):
    cfg = make_cfg("resume=true")
    with pytest.raises(run_state.ResumeError, match=r"no checkpoint .*last\.pt.*resume=false"):
        job.run(cfg)


def test_run_folder_ignores_how_paths_are_spelled(tmp_path):
    a = compose(["debug=tiny"], root=tmp_path)
    b = compose(["debug=tiny", f"paths.root={tmp_path}/../{tmp_path.name}"])
    assert run_state.run_key(a) == run_state.run_key(b)
    assert run_state.run_key(a) != run_state.run_key(compose(["debug=tiny", "seed=1"], root=tmp_path))


def test_nan_stops_the_run_and_keeps_the_last_good_checkpoint(make_cfg):
    cfg = make_cfg("train.num_generations=5", "train.checkpoint_every=2")

    def poison(trainer, metrics):
        if trainer.generation == 3:
            for p in trainer.critics["prey"].parameters():
                p.data.fill_(float("nan"))

    with pytest.raises(NonFiniteError, match=r"non-finite .* at generation 3.*last good checkpoint"):
        job.run(cfg, callback=poison)
    ck = run_state.load(run_state.run_dir(cfg) / "last.pt")["state"]
    assert ck["generation"] == 2
    assert all(torch.isfinite(v).all() for v in ck["critics"]["prey"].values())


def test_predator_prey_joint_shaped_bc_ema(make_cfg):
    cfg = make_cfg(
        "expert=couzin_predator_prey", "trainer=es", "discriminator=joint", "critic.input=embedding", "reward=shaped",
        "stabiliser=[bc_pretrain,ema,es_clip]", "stabiliser.ema.start=1", "stabiliser.ema.every=1",
        "train.num_generations=3",
    )
    tr = job.build(cfg, torch.device("cpu"))
    start = {r: tr.policies[r].get_flat("pin").clone() for r in tr.roles}
    ev = Evaluator(tr)
    seen = {}
    for g in range(3):
        tr.generation = g
        seen.update(tr.generation_step(ev)[0])
    assert set(tr.roles) == {"predator", "prey"} and tr.critic_keys == ("joint",)
    for r in tr.roles:
        assert not torch.equal(start[r], tr.policies[r].get_flat("pin"))  # both sides trained
        for m in ("pin", "an"):
            assert seen[f"es/{r}/{m}/step_norm"] <= tr.stab.clip_alpha * float(tr.es[f"{r}/{m}"].theta.norm()) * 1.01 + 1e-6
        assert f"eval/{r}/sinkhorn" in seen
    assert "critic/joint/gap" in seen and seen["ema/active"] == 1.0
    assert "rollout/escape_alignment" in seen
    # the EMA holds an average, not the online weights
    assert not torch.equal(tr.emas["prey"].ema_model.get_flat("pin"), tr.policies["prey"].get_flat("pin"))
    # control: with sigma > 0 but a zero ES learning rate the policies stay where they were, so
    # the change above is the ES update, not perturbation noise left in the weights
    still = make_cfg("expert=couzin_predator_prey", "trainer=es", "discriminator=joint", "critic.input=embedding", "reward=shaped",
                     "stabiliser=[es_clip]", "es.prey.lr=0", "es.predator.lr=0")
    tr0 = job.build(still, torch.device("cpu"))
    start = {r: tr0.policies[r].get_flat("pin").clone() for r in tr0.roles}
    for g in range(2):
        tr0.generation = g
        tr0.generation_step(None)
    for r in tr0.roles:
        assert float(tr0.es[f"{r}/pin"].sigma) > 0
        assert torch.equal(start[r], tr0.policies[r].get_flat("pin")), r


def test_bc_pretrain_starts_from_the_bc_weights(make_cfg):
    cfg = make_cfg("stabiliser=[bc_pretrain]")
    ds = inputs.expert_dataset(cfg, "cpu")
    bc = inputs.bc_policies(cfg, ds, "cpu")
    tr = GailTrainer(cfg, ds, inputs.encoders(cfg, ds, "cpu"), torch.device("cpu"), bc=bc)
    assert torch.equal(tr.policies["prey"].get_flat("an"), bc["prey"].get_flat("an"))
    with pytest.raises(ValueError, match="bc_pretrain is on but no BC policies"):
        GailTrainer(cfg, ds, inputs.encoders(cfg, ds, "cpu"), torch.device("cpu"))


def test_prey_only_trains_only_prey_and_per_role_is_default(make_cfg):
    cfg = make_cfg("train.num_generations=2")
    assert cfg.discriminator.mode == "per_role"
    s = job.run(cfg)
    assert set(s.in_band) == {"prey"}
    assert (run_state.run_dir(cfg) / "best.pt").exists() and (run_state.run_dir(cfg) / "summary.json").exists()
    with pytest.raises(ValueError, match="joint needs a predator-prey expert"):
        job.run(make_cfg("discriminator=joint", "train.num_generations=1"))


def test_best_pt_holds_the_weights_that_were_scored(make_cfg):
    cfg = make_cfg("train.num_generations=4", "train.performance_eval=1")
    s = job.run(cfg)
    best = run_state.load(run_state.run_dir(cfg) / "best.pt")["state"]
    assert best["generation"] == s.best_generation
    tr = job.build(cfg, torch.device("cpu"))
    ev = Evaluator(tr)
    last = run_state.load(run_state.run_dir(cfg) / "last.pt")["state"]
    ev.load_state_dict(last["evaluator"])
    again = run_state.rescore(tr, ev, best)
    for k, v in best["values"].items():
        assert again[k] == pytest.approx(v, rel=1e-5, abs=1e-7), k
    # and the weights differ from the final ones (the run moved on after selecting them)
    if s.best_generation != s.generations - 1:
        assert any(not torch.equal(best["policies"]["prey"][k], last["policies"]["prey"][k])
                   for k in best["policies"]["prey"])


def test_held_out_verdicts_are_logged_with_band_and_sustained(make_cfg):
    cfg = make_cfg("train.num_generations=5", "train.performance_eval=1", "train.final_batches=4")
    s = job.run(cfg)
    f = s.final
    for src in ("best", "last"):
        for m in ("sinkhorn", "mmd", "feat_sinkhorn", "feat_energy"):
            base = f"final/{src}/prey/{m}"
            assert math.isfinite(f[f"{base}_mean"]) and f[f"{base}_std"] >= 0
            assert f[f"{base}_in_band"] == float(f[f"{base}_mean"] <= f[f"{base}_band_upper"])
            assert f[f"{base}_sustained"] in (0.0, 1.0)  # one evaluation (gen 4) in the last 20 %
    assert f["final/split_is_val"] == 1.0
    assert "val" in s.baseline and "train" in s.baseline


def test_sustained_counts_only_the_last_fifth():
    hist = [(g, {"eval/prey/sinkhorn": v}) for g, v in enumerate([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1])]
    assert sustained(hist, "eval/prey/sinkhorn", 0.5, 10) == 0.5
    assert math.isnan(sustained(hist[:5], "eval/prey/sinkhorn", 0.5, 10))


def test_critic_balance_skips_steps_while_the_gap_is_above_max_gap(make_cfg):
    cfg = make_cfg("critic.max_gap=-1.0")  # any gap is above -1: no critic step at all
    tr = job.build(cfg, torch.device("cpu"))
    before = [q.clone() for q in tr.critics["prey"].parameters()]
    m = tr.update_critics(tr.collect_policy().windows, 0)
    assert m["critic/prey/updates"] == 0.0 and m["critic/prey/grad_norm"] > 0
    assert all(torch.equal(a, b) for a, b in zip(before, tr.critics["prey"].parameters(), strict=True))
    tr2 = job.build(make_cfg(), torch.device("cpu"))
    m2 = tr2.update_critics(tr2.collect_policy().windows, 0)
    assert m2["critic/prey/updates"] == float(tr2.cfg.critic.prey.balance)
    assert any(not torch.equal(a, b) for a, b in zip(before, tr2.critics["prey"].parameters(), strict=True))


def test_a_per_role_bc_weight_keeps_the_bc_loss_of_that_role_only(make_cfg):
    # train.bc_weight={prey: w}: the prey's fitness has the BC term, the predator's not
    cfg = make_cfg("expert=couzin_predator_prey", "trainer=ppo_predator", "lever=none", "bc=default",
                   "train.bc_weight={prey:1000}", "stabiliser=[]", "es.num_perturbations=2")
    tr = job.build(cfg, torch.device("cpu"))
    m, _ = tr.generation_step(None)
    assert "es/prey/bc_mse" in m and "es/predator/bc_mse" not in m
    assert m["es/prey/reward_mean"] < -1000 * 0.9 * m["es/prey/bc_mse"]


def test_the_spread_of_each_fitness_term_is_logged_and_the_bc_term_scales_with_its_weight(make_cfg):
    # es/<role>/critic_fitness_std and bc_fitness_std: which term ranks the members. Generation
    # 0's population and BC batch do not depend on the weight, so the BC term's spread is linear
    # in it and the critic's part is unchanged.
    ms = []
    for w in (1, 10):
        tr = job.build(make_cfg("lever=none", "trainer=es", f"train.bc_weight={w}", "stabiliser=[]",
                                "es.num_perturbations=4"),
                       torch.device("cpu"))
        ms.append(tr.generation_step(None)[0])
    assert ms[0]["es/prey/bc_fitness_std"] > 0 and ms[0]["es/prey/critic_fitness_std"] > 0
    assert ms[1]["es/prey/bc_fitness_std"] == pytest.approx(10 * ms[0]["es/prey/bc_fitness_std"], rel=1e-5)
    assert ms[1]["es/prey/critic_fitness_std"] == pytest.approx(ms[0]["es/prey/critic_fitness_std"], rel=1e-6)


def _bc_mse(tr):
    idx = tr.ds.split["train"]
    params = (tr.policies["prey"].get_flat("pin")[None], tr.policies["prey"].get_flat("an")[None])
    return float(tr.population_bc_mse("prey", params, idx)[0])


@pytest.mark.parametrize("lr", [0.1, 0.0])
def test_es_with_a_kept_bc_loss_moves_towards_the_expert_actions(make_cfg, lr):
    cfg = make_cfg("lever=none", "trainer=es", "train.bc_weight=1000", "train.bc_batch=64", f"es.prey.lr={lr}",
                   "stabiliser=[]", "es.num_perturbations=8")
    tr = job.build(cfg, torch.device("cpu"))
    start = _bc_mse(tr)
    for g in range(14):
        tr.generation = g
        m, _ = tr.generation_step(None)
    assert "es/prey/bc_mse" in m
    if lr > 0:
        assert _bc_mse(tr) < 0.9 * start
    else:  # the update switched off: nothing moves
        assert _bc_mse(tr) == pytest.approx(start)
