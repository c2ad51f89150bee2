"""The ``trainer`` group through the GAIL job: every trainer shares critics, metrics,
checkpoints, resume and the NaN guard; options that do not combine are refused by name."""

import math

import pytest
import torch

from ppgail.config import compose
from ppgail.stages import gail as job
from ppgail.train import run_state

GRAD = ["trainer.worlds=4", "trainer.horizon=6"]


def _ov(trainer):
    extra = GRAD + (["trainer.bptt_steps=3"] if trainer == "bptt" else ["trainer.minibatch=64", "trainer.epochs=1"] if trainer == "ppo" else [])
    return [f"trainer={trainer}", *(extra if trainer != "es" else [])]


@pytest.mark.parametrize("trainer, extra", [("ppo", []), ("bptt", []), ("ppo", ["trainer.roles=[predator]"])])
def test_gradient_trainers_run_the_shared_loop_and_resume_exactly(tmp_path, trainer, extra):
    ov = ["debug=tiny", "tracker=none", "expert=couzin_predator_prey", "train.num_generations=4",
          "train.checkpoint_every=2", *_ov(trainer), *extra]
    grad_role = "predator" if extra else "prey"
    ref = job.run(compose([*ov, "run_name=ref"], root=tmp_path))
    assert ref.generations == 4 and set(ref.in_band) == {"predator", "prey"}
    a = run_state.load(tmp_path / "data/gail/couzin_predator_prey/ref/last.pt")["state"]
    assert a["updater"]["iteration"] == 4  # one policy iteration per generation, none lost

    def kill(tr, m):
        assert f"{trainer}/{grad_role}/grad_norm" in m and "critic/prey/gap" in m
        if tr.generation == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        job.run(compose([*ov, "run_name=cut"], root=tmp_path), callback=kill)
    job.run(compose([*ov, "run_name=cut", "resume=true"], root=tmp_path))
    b = run_state.load(tmp_path / "data/gail/couzin_predator_prey/cut/last.pt")["state"]
    assert b["updater"]["iteration"] == 4
    for r in ("predator", "prey"):
        for k in a["policies"][r]:
            assert torch.allclose(a["policies"][r][k], b["policies"][r][k], atol=1e-6), (r, k)
    for k in a["es"]:  # the ES roles of a per-role run resume their search distributions too
        assert torch.allclose(a["es"][k]["theta"], b["es"][k]["theta"], atol=1e-6), k


@pytest.mark.parametrize("trainer", ["ppo", "bptt"])
def test_per_role_trainers_gradient_predator_es_prey(make_cfg, trainer):
    """trainer.roles=[predator]: the gradient trainer updates only the predator, ES only the
    prey; switching off either update (its learning rate 0) freezes exactly that role."""
    def run(*extra):
        tr = job.build(make_cfg("expert=couzin_predator_prey", *_ov(trainer), "trainer.roles=[predator]",
                                *extra), torch.device("cpu"))
        start = {r: p.get_flat("an").clone() for r, p in tr.policies.items()}
        es0 = {k: s.theta.clone() for k, s in tr.es.items()}
        ms = [tr.generation_step(None)[0] for _ in range(2)]
        moved = {r: float((p.get_flat("an") - start[r]).norm()) for r, p in tr.policies.items()}
        return tr, ms[-1], moved, es0

    tr, m, moved, es0 = run()
    assert tr.grad_roles == ("predator",) and tr.es_roles == ("prey",)
    assert tr.trainer_label == f"{trainer}(predator)+es(prey)"
    assert set(tr.updater.opts) == {"predator"}
    assert f"{trainer}/predator/grad_norm" in m and f"{trainer}/prey/grad_norm" not in m
    assert "es/prey/an/step_norm" in m and not any(k.startswith("es/predator/") for k in m)
    assert moved["predator"] > 0 and moved["prey"] > 0
    assert all(torch.equal(tr.es[k].theta, es0[k]) for k in es0 if k.startswith("predator/"))
    assert not any(p.requires_grad for p in tr.policies["prey"].parameters())
    _, _, moved, _ = run("trainer.lr=0")
    assert moved["predator"] == 0 and moved["prey"] > 0
    _, _, moved, _ = run("es.prey.lr=0")
    assert moved["predator"] > 0 and moved["prey"] == 0


@pytest.mark.parametrize("ov, match", [
    (["trainer=es", "+trainer.roles=[predator]"], "trainer.roles=.*does not combine with trainer=es"),
    (["trainer=ppo", "trainer.roles=[shark]"], r"trainer.roles=\['shark'\].*unknown: \['shark'\]"),
    (["trainer=ppo", "trainer.roles=[]"], "must not be empty"),
])
def test_bad_trainer_roles_are_named(make_cfg, ov, match):
    with pytest.raises(ValueError, match=match):
        job.build(make_cfg("expert=couzin_predator_prey", *ov, *(GRAD if "trainer=ppo" in ov else [])),
                  torch.device("cpu"))


def test_resume_with_another_trainer_is_refused(tmp_path):
    ov = ["debug=tiny", "tracker=none", "lever=none", "trainer=es", "train.num_generations=2", "run_name=x"]
    job.run(compose(ov, root=tmp_path))
    with pytest.raises(run_state.ResumeError, match="trainer=ppo"):
        job.run(compose([*ov, "resume=true", "trainer=ppo", *GRAD], root=tmp_path))


@pytest.mark.parametrize("trainer", ["es", "ppo", "bptt"])
def test_video_expert_with_shaped_reward_works_with_every_trainer(make_cfg, trainer):
    from test_train_cli import _video_tracks

    cfg = make_cfg("expert=video", "reward=shaped", "train.num_generations=2", *_ov(trainer))
    _video_tracks(__import__("pathlib").Path(cfg.expert.tracks))
    s = job.run(cfg)
    assert s.generations == 2 and set(s.in_band) == {"predator", "prey"}


def test_shaped_reward_adds_the_per_agent_range_terms(make_cfg):
    base = job.build(make_cfg("expert=couzin_predator_prey", "trainer=bptt", *GRAD), torch.device("cpu"))
    shaped = job.build(make_cfg("expert=couzin_predator_prey", "trainer=bptt", "reward=shaped",
                                "reward.lambda_avoid=2.0", "reward.lambda_attack=3.0", *GRAD), torch.device("cpu"))
    win = base.collect_policy().windows
    from ppgail.train.relational import relational_features

    r0, r1 = base.reward_fn()(win), shaped.reward_fn()(win)
    for role, lam, sign in (("prey", 2.0, 1.0), ("predator", 3.0, -1.0)):
        f, fv = relational_features(win[role], role, 1)
        v = r1[role][1]
        diff = (r1[role][0] - r0[role][0])[v]
        assert torch.allclose(diff, sign * lam * f[..., 2][v], atol=1e-5)


def test_critic_on_relational_features(make_cfg):
    s = job.run(make_cfg("expert=couzin_predator_prey", "critic.input=features", "train.num_generations=2"))
    assert s.generations == 2


@pytest.mark.parametrize("extra", [["trainer=es"], ["trainer=bptt", *GRAD]])
def test_critic_input_per_role(make_cfg, extra):
    """critic.input={predator: features, prey: embedding}: each critic reads its own input;
    one ES generation and one BPTT iteration run on it."""
    from ppgail.models.critic import N_RELATIONAL

    tr = job.build(make_cfg("expert=couzin_predator_prey", "critic.input={predator:features,prey:embedding}",
                            *extra), torch.device("cpu"))
    assert tr.critic_modes == {"predator": "features", "prey": "embedding"}
    assert tr.critic_mode == {"predator": "features", "prey": "embedding"}
    assert tr._critic_in_dim("predator") == N_RELATIONAL
    assert tr._critic_in_dim("prey") == int(tr.encoders["prey"].out_dim)
    h, _ = tr.embed(("predator", "prey"), tr.collect_policy().windows)
    assert set(h) == {"prey"}                      # the predator is not encoded for its critic
    m, _ = tr.generation_step(None)
    assert all(math.isfinite(v) for k, v in m.items() if k.startswith("critic/"))
    with pytest.raises(ValueError, match="critic.input for predator must be one of"):
        job.build(make_cfg("expert=couzin_predator_prey", "critic.input={predator:feature}"), torch.device("cpu"))


def test_per_role_critic_input_is_tagged_in_mlflow(tmp_path):
    """A per-role critic.input reaches the MLflow run as a readable tag (it once crashed the
    job: MLflow cannot store a dict as a tag)."""
    from mlflow.tracking import MlflowClient

    from ppgail.config import compose

    cfg = compose(["debug=tiny", "expert=couzin_predator_prey", "trainer=es",
                   "critic.input={predator:features,prey:embedding}", "train.num_generations=1"],
                  root=tmp_path)
    s = job.run(cfg)
    tags = MlflowClient(tracking_uri=cfg.paths.mlflow_uri).get_run(s.run_id).data.tags
    assert tags["critic_input"] == "predator:features,prey:embedding"


@pytest.mark.parametrize("bad, match", [
    (["discriminator=joint", "trainer=ppo", "critic.input=embedding"], "trainer=ppo does not combine with discriminator=joint"),
    (["discriminator=joint", "critic.input=features"], "critic.input=features does not combine with discriminator=joint"),
    (["trainer=bptt", "env.boundary=periodic"], "periodic"),
])
def test_options_that_do_not_combine_are_named(make_cfg, bad, match):
    grad = GRAD if any(b.startswith("trainer=") for b in bad) else []
    with pytest.raises(ValueError, match=match):
        job.build(make_cfg("expert=couzin_predator_prey", *bad, *grad), torch.device("cpu"))


def test_attack_stratified_start_states(make_cfg):
    tr = job.build(make_cfg("expert=couzin_predator_prey", "trainer.stratify.attack_share=1.0",
                            "trainer.stratify.radius=30"), torch.device("cpu"))
    idx = tr.start_indices(32)
    assert set(idx.tolist()) <= set(tr.sampler.attack.tolist())


def test_levers_compose_with_every_trainer():
    from ppgail.config import active_stabilisers

    for t in ("es", "ppo", "bptt"):
        c = compose([f"trainer={t}", "lever=bc_kept"])
        assert "bc_pretrain" in active_stabilisers(c) and c.lever_name == "bc_kept"
        assert (c.train.bc_weight, c.trainer.bc_weight) == (10.0, 1.0)
    assert compose(["lever=critic_features"]).critic.input == "features"
    assert compose(["lever=stratified"]).trainer.stratify.attack_share == 0.5
    assert compose(["lever=pooled_noise"]).policy.noise == "pooled"
    assert compose(["lever=protect_aug"]).encoder.augment.protect_relations is True


def test_chase_ablation_sweep_runs_on_joblib_with_one_mlflow_run_per_job(tmp_path):
    """The sweep config, cut down to 2 jobs, through Hydra's multirun and the joblib launcher."""
    import subprocess
    import sys

    from mlflow.tracking import MlflowClient

    cmd = [sys.executable, "train.py", "-m", "experiment=chase_ablation", "debug=tiny",
           "hydra/launcher=joblib_local", "hydra.launcher.n_jobs=1", f"paths.root={tmp_path}",
           "trainer=es", "lever=none,critic_features", "seed=0", "train.num_generations=1",
           f"hydra.sweep.dir={tmp_path}/multirun"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                       cwd=__import__("pathlib").Path(__file__).parents[1])
    assert r.returncode == 0, r.stderr[-2000:]
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path}/outputs/mlflow.db")
    runs = client.search_runs([e.experiment_id for e in client.search_experiments()])
    runs = [x for x in runs if x.data.tags.get("stage") == "gail"]
    names = sorted(x.info.run_name for x in runs if x.data.tags.get("sweep") == "chase_ablation")
    assert names == ["chase-es-critic_features-s0", "chase-es-none-s0"]
    assert all(x.info.status == "FINISHED" for x in runs)


def test_time_budget_stops_the_run_and_still_reports(make_cfg):
    s = job.run(make_cfg("train.num_generations=50", "train.time_budget_s=0"))
    assert s.generations == 0 and "final/last/prey/feat_sinkhorn_mean" in s.final


def test_deadline_counts_from_the_job_start_and_stops_the_run(make_cfg):
    """train.deadline_s counts the job's inputs (BC, encoder) too; time_budget_s only training."""
    from omegaconf import OmegaConf

    from ppgail.config import ConfigError, validate_config

    t = OmegaConf.create({"time_budget_s": None, "deadline_s": 100})
    assert job.stop_reason(t, now=150.0, t_start=60.0, t_job=0.0).startswith("train.deadline_s=100")
    assert job.stop_reason(t, now=90.0, t_start=60.0, t_job=0.0) is None
    t.time_budget_s = 20
    assert job.stop_reason(t, now=90.0, t_start=60.0, t_job=0.0).startswith("train.time_budget_s=20")
    assert job.stop_reason(OmegaConf.create({}), now=1e9, t_start=0.0, t_job=0.0) is None
    with pytest.raises(ConfigError, match="train.deadline_s = -1"):
        validate_config(make_cfg("train.deadline_s=-1"))
    # the tiny job's inputs take more than 0 s: the loop stops before its first generation
    s = job.run(make_cfg("train.num_generations=50", "train.deadline_s=0"))
    assert s.generations == 0 and "final/last/prey/feat_sinkhorn_mean" in s.final


def test_null_fitness_steps_without_the_critic(make_cfg):
    """train.null_fitness=[predator]: the predator's ES step no longer depends on its critic
    (a random walk, the null control); without it, the same change of critic changes the step.
    (critic.input=features: the tiny encoder's embeddings are collapsed, the features are not.)"""
    import copy

    def steps(*extra):
        tr = job.build(make_cfg("expert=couzin_predator_prey", "trainer=es", "critic.input=features", *extra),
                       torch.device("cpu"))
        saved = (copy.deepcopy(tr.es), tr.g_cpu.get_state(), tr.g_dev.get_state())
        out = []
        for flip in (False, True):
            tr.es = copy.deepcopy(saved[0])
            tr.g_cpu.set_state(saved[1]), tr.g_dev.set_state(saved[2])
            if flip:
                with torch.no_grad():
                    last = list(tr.critics["predator"].parameters())
                    last[-2].mul_(-1.0), last[-1].mul_(-1.0)   # the score's sign: ranks reversed
            tr.es_step(0)
            out.append({k: s.theta.clone() for k, s in tr.es.items() if k.startswith("predator/")})
        return out, saved[0]

    (a, b), start = steps("train.null_fitness=[predator]")
    assert all(torch.equal(a[k], b[k]) and not torch.equal(a[k], start[k].theta) for k in a)
    (a, b), _ = steps()
    assert any(not torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="train.null_fitness"):
        job.build(make_cfg("expert=couzin_predator_prey", "train.null_fitness=[shark]"), torch.device("cpu"))
    with pytest.raises(ValueError, match=r"train.null_fitness=\['predator'\]: \['predator'\] not among the roles ES"):
        job.build(make_cfg("expert=couzin_predator_prey", "trainer=ppo_predator", "train.null_fitness=[predator]",
                           *GRAD), torch.device("cpu"))


@pytest.mark.parametrize("replay", [[], ["critic.replay.size=64", "critic.replay.share=0.5"]])
def test_attack_stratified_critic_batches_stratify_the_policy_windows_too(make_cfg, replay):
    # attack_share 1: every policy window the critics see is an attack window, as the expert's are
    from ppgail.train.stratify import window_attack_mask

    # the pre-session-15 default (ES prey, 16 start states): its rollout has both kinds of window
    tr = job.build(make_cfg("expert=couzin_predator_prey", "trainer=ppo_predator", "lever=bc_kept",
                            "trainer.stratify.attack_share=1.0", "trainer.stratify.radius=2", *replay),
                   torch.device("cpu"))
    col = tr.collect_policy()
    w = col.windows["predator"]
    att = window_attack_mask(w.x, w.mask, 2.0, tr.arena.dist_scale)
    assert att.any() and not att.all()  # the rollout has both kinds, so the test can fail
    seen = []
    orig = tr.embed

    def spy(roles, win, std):
        if win is not None and "predator" in win:
            seen.append(window_attack_mask(win["predator"].x, win["predator"].mask, 2.0,
                                           tr.arena.dist_scale))
        return orig(roles, win, std)

    tr.embed = spy
    m = tr.update_critics(col.windows, 0)
    assert m["critic/policy_attack_share"] == pytest.approx(float(att.float().mean()))
    # the expert batches are all attacks by construction; the policy batches must be too
    assert seen and all(bool(s.all()) for s in seen)
