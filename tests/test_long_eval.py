"""In-run long-horizon evaluation (``train.long_eval``, ppgail.train.long_eval): its curves,
selection of ``best.pt`` on it, re-scoring, that it leaves training untouched, its errors."""

import copy
import math

import pytest
import torch

from ppgail.analysis import long_horizon as lh
from ppgail.stages import gail as job
from ppgail.train import run_state
from ppgail.train.evaluation import Evaluator
from ppgail.train.long_eval import long_sustained

LONG = ["expert=couzin_predator_prey", "trainer=es", "train.long_eval.every=1",
        "train.long_eval.horizon=10", "train.long_eval.episodes=4", "train.long_eval.repeats=2",
        "train.long_eval.points=200"]


def _history(cfg, run_id, key):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=cfg.paths.mlflow_uri)
    return {m.step: m.value for m in client.get_metric_history(run_id, key)}


def test_best_pt_is_selected_on_the_long_horizon_curve_and_rescores(tmp_path):
    from ppgail.config import compose

    cfg = compose(["debug=tiny", *LONG, "train.num_generations=5",
                   "train.select_on=long/feat_sinkhorn"], root=tmp_path)
    s = job.run(cfg)
    ratio = _history(cfg, s.run_id, "long/feat_sinkhorn_band_ratio")
    assert sorted(ratio) == [0, 1, 2, 3, 4]
    assert s.best_generation == min(ratio, key=ratio.get)
    for r in ("predator", "prey"):
        per_role = _history(cfg, s.run_id, f"long/{r}/feat_sinkhorn_band_ratio")
        assert all(per_role[g] <= ratio[g] + 1e-12 for g in ratio)  # the worst role is the key
        assert 0.0 <= s.final[f"final/long_sustained/{r}/feat_sinkhorn"] <= 1.0
    assert list(_history(cfg, s.run_id, "long/expert/pursuit_alignment_mean")) == [0]
    # which way each role turns near its target, on fixed training windows (flee.turn_rates)
    expert_turn = _history(cfg, s.run_id, "long/expert/prey/turn_share")
    assert list(expert_turn) == [0] and expert_turn[0] > 0.7  # the Couzin prey flee
    for r in ("predator", "prey"):
        turn = _history(cfg, s.run_id, f"long/{r}/turn_share")
        assert sorted(turn) == sorted(ratio) and all(0.0 <= v <= 1.0 for v in turn.values())
    best = run_state.load(run_state.run_dir(cfg) / "best.pt")["state"]
    assert best["values"]["long/feat_sinkhorn_band_ratio"] == pytest.approx(ratio[s.best_generation])
    tr = job.build(cfg, torch.device("cpu"))
    ev = Evaluator(tr)
    ev.load_state_dict(run_state.load(run_state.run_dir(cfg) / "last.pt")["state"]["evaluator"])
    again = run_state.rescore(tr, ev, best)
    for k, v in best["values"].items():
        if k.startswith("long/"):
            assert again[k] == pytest.approx(v, rel=1e-5, abs=1e-7), k


def test_the_long_evaluation_leaves_training_unchanged(make_cfg):
    on = job.run(make_cfg(*LONG, "train.num_generations=2", "run_name=on"))
    off = job.run(make_cfg(*LONG[:2], "train.num_generations=2", "run_name=off"))
    a = run_state.load(on.run_dir + "/last.pt")["state"]["policies"]
    b = run_state.load(off.run_dir + "/last.pt")["state"]["policies"]
    for r in ("predator", "prey"):
        for k in a[r]:
            assert torch.equal(a[r][k], b[r][k]), (r, k)
    assert "final/long_sustained/prey/feat_sinkhorn" in on.final
    assert "final/long_sustained/prey/feat_sinkhorn" not in off.final


def test_long_eval_config_errors_name_the_field(make_cfg):
    with pytest.raises(ValueError, match=r"train.select_on=long/feat_sinkhorn .* train.long_eval.every > 0"):
        job.run(make_cfg("train.select_on=long/feat_sinkhorn", "train.num_generations=1"))
    with pytest.raises(ValueError, match=r"freeze_ratio=1.0 .*every > 0 \(got 0\)"):
        job.run(make_cfg("train.long_eval.freeze_ratio=1.0", "train.num_generations=1"))
    with pytest.raises(ValueError, match=r"freeze_roles among this run's roles \['prey'\] \(unknown: \['predator'\]\)"):
        job.run(make_cfg("train.long_eval.every=1", "train.long_eval.freeze_ratio=1.0",
                         "train.long_eval.freeze_roles=[predator]", "train.num_generations=1"))
    with pytest.raises(ValueError, match=r"turn_radius > 0 .*turn_windows >= 0 .*turn_radius=-1.0"):
        job.run(make_cfg("train.long_eval.every=1", "train.long_eval.turn_radius=-1",
                         "train.num_generations=1"))
    with pytest.raises(ValueError, match="episodes >= 4"):
        job.run(make_cfg("train.long_eval.every=1", "train.long_eval.episodes=2",
                         "train.num_generations=1"))


def test_long_sustained_counts_the_last_fifth():
    hist = [(g, {"long/prey/feat_sinkhorn_band_ratio": v})
            for g, v in ((0, 0.5), (7, 2.0), (8, 0.9), (9, 1.1))]
    out = long_sustained(hist, ["prey", "predator"], 10)
    assert out["final/long_sustained/prey/feat_sinkhorn"] == pytest.approx(0.5)  # 8 and 9
    assert math.isnan(out["final/long_sustained/predator/feat_sinkhorn"])


class _Std:
    """A standardiser stand-in: the prey features are the positions themselves."""

    mean = {"prey": None}

    @staticmethod
    def features(st):
        return {"prey": st["pos"].reshape(-1, 2)}


def test_feature_table_with_a_given_band_skips_the_reference_rows_and_keeps_the_values():
    g = torch.Generator().manual_seed(0)
    ref = {"pos": torch.randn(6, 5, 3, 2, generator=g)}
    pol = {"pos": torch.randn(6, 5, 3, 2, generator=g) + 1.0}
    full = lh.feature_table({"expert": ref, "policy": pol}, "expert", _Std, 3, 10_000,
                            torch.Generator().manual_seed(1))
    band = {(r.role, r.distance): r.band_upper for r in full[full.source == "expert"].itertuples()}
    given = lh.feature_table({"expert": ref, "policy": pol}, "expert", _Std, 3, 10_000,
                             torch.Generator().manual_seed(1), band=band)
    assert set(given.source) == {"policy"}
    want = full[full.source == "policy"].reset_index(drop=True)
    for col in ("mean", "std", "band_upper", "in_band"):
        assert given[col].tolist() == pytest.approx(want[col].tolist()), col


def test_a_reference_too_short_for_the_horizon_names_the_training_key(make_cfg, monkeypatch):
    def short(*a, **k):
        raise lh.HorizonError("the expert tracks give at most 3 consecutive frames")

    monkeypatch.setattr(lh, "reference_from", short)
    tr = job.build(make_cfg(*LONG), torch.device("cpu"))
    with pytest.raises(ValueError, match=r"train.long_eval.horizon=10 on the training split: "
                                         r"the expert tracks give at most 3"):
        Evaluator(tr).long.reference()


FREEZE = [*LONG, "train.long_eval.freeze_ratio=1e9", "train.long_eval.freeze_after=2"]


def test_freeze_stops_the_role_at_the_weights_judged_and_the_other_goes_on(make_cfg):
    seen, flags = {}, []

    def watch(trainer, metrics):  # after generation g: what generation g + 1 will roll out
        seen[trainer.generation] = {r: copy.deepcopy(p.state_dict())
                                    for r, p in trainer.rollout_policies().items()}
        flags.append((metrics["long/predator/frozen"], metrics["long/prey/frozen"]))

    s = job.run(make_cfg(*FREEZE, "train.long_eval.freeze_roles=[prey]", "train.num_generations=4"),
                callback=watch)
    last = run_state.load(s.run_dir + "/last.pt")["state"]
    assert last["frozen"] == {"prey": 1}   # ratio <= 1e9 at generations 0 and 1: stopped at 1
    for k, v in last["policies"]["prey"].items():
        assert torch.equal(v, seen[1]["prey"][k]), k  # the weights generation 1 evaluated
    assert any(not torch.equal(v, seen[1]["predator"][k]) for k, v in last["policies"]["predator"].items())
    assert flags == [(0.0, 0.0), (0.0, 1.0), (0.0, 1.0), (0.0, 1.0)]
    assert s.final["final/frozen/prey/generation"] == 1.0
    assert "final/frozen/predator/generation" not in s.final  # not among freeze_roles
    assert "prey stopped at generation 1" in job.verdict_text(s)


def test_a_threshold_never_met_leaves_training_unchanged(make_cfg):
    never = job.run(make_cfg(*LONG, "train.long_eval.freeze_ratio=1e-9", "train.num_generations=3",
                             "run_name=never"))
    off = job.run(make_cfg(*LONG, "train.num_generations=3", "run_name=off"))
    a = run_state.load(never.run_dir + "/last.pt")["state"]
    b = run_state.load(off.run_dir + "/last.pt")["state"]
    assert a["frozen"] == {} and a["freeze_streak"] == {"predator": 0, "prey": 0}
    for r in ("predator", "prey"):
        for k in a["policies"][r]:
            assert torch.equal(a["policies"][r][k], b["policies"][r][k]), (r, k)


def test_a_stopped_gradient_role_and_its_streak_survive_a_kill(tmp_path):
    """trainer=ppo_predator, the predator stopped after 3 evaluations in a row (generation 2).
    The checkpoint after generation 1 holds a streak of 2, so the resumed run must stop the
    predator at generation 2 as the uninterrupted one does, and PPO must not step after it."""
    from ppgail.config import compose

    ov = ["debug=tiny", "tracker=none", *LONG[:1], *LONG[2:], "trainer=ppo_predator",
          "trainer.minibatch=64", "trainer.epochs=1", "trainer.worlds=4", "trainer.horizon=8",
          "train.num_generations=5", "train.checkpoint_every=2", "train.long_eval.freeze_ratio=1e9",
          "train.long_eval.freeze_after=3", "train.long_eval.freeze_roles=[predator]"]
    job.run(compose([*ov, "run_name=ref"], root=tmp_path))
    a = run_state.load(tmp_path / "data/gail/couzin_predator_prey/ref/last.pt")["state"]
    assert a["frozen"] == {"predator": 2}
    assert a["updater"]["iteration"] == 2  # PPO stepped at generations 0 and 1 only

    def kill(tr, m):
        if tr.generation == 3:  # generation 2 done, checkpoint written after generation 1
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        job.run(compose([*ov, "run_name=cut"], root=tmp_path), callback=kill)
    job.run(compose([*ov, "run_name=cut", "resume=true"], root=tmp_path))
    b = run_state.load(tmp_path / "data/gail/couzin_predator_prey/cut/last.pt")["state"]
    assert b["frozen"] == a["frozen"] and b["updater"]["iteration"] == 2
    for r in ("predator", "prey"):
        for k in a["policies"][r]:
            assert torch.allclose(a["policies"][r][k], b["policies"][r][k], atol=1e-6), (r, k)


def test_heading_channels_reach_the_in_run_judge(make_cfg):
    cfg = make_cfg(*LONG, "evaluate.feature_headings=true", "train.num_generations=1")
    tr = job.build(cfg, torch.device("cpu"))
    ev = Evaluator(tr)
    assert ev.std.headings and ev.long.std is ev.std
    assert ev.std.mean["prey"].numel() == 2 + 3 * 5 + 6  # speed, turn; 3 neighbours; predator
    out = ev.long.evaluate(tr.rollout_policies())
    assert math.isfinite(out["long/prey/feat_sinkhorn_band_ratio"])


def test_a_school_order_critic_trains_in_the_loop(make_cfg):
    """critic.input=order for the prey (embedding + school order): the critic has the width
    and the loop runs with it, ES prey and a PPO predator on relational features."""
    cfg = make_cfg("expert=couzin_predator_prey", "trainer=ppo_predator", "trainer.worlds=4",
                   "trainer.horizon=6", "trainer.minibatch=64", "trainer.epochs=1",
                   "critic.input={predator:features,prey:order}", "train.num_generations=2")
    tr = job.build(cfg, torch.device("cpu"))
    assert tr.critics["prey"].in_dim == int(tr.encoders["prey"].out_dim) + 2
    before = {k: v.clone() for k, v in tr.critics["prey"].state_dict().items()}
    m, _ = tr.generation_step(None)
    assert math.isfinite(m["critic/prey/gap"])
    assert any(not torch.equal(v, before[k]) for k, v in tr.critics["prey"].state_dict().items())


CHASE = ["pursuit_alignment_mean", "threatened_escape_alignment_mean", "contact_rate",
         "nearest_prey_distance_mean", "polarization"]


def test_best_pt_is_selected_on_the_chase_score_the_worst_of_its_ratios(tmp_path):
    from ppgail.config import compose

    cfg = compose(["debug=tiny", *LONG, "train.num_generations=4", "train.select_on=long/chase"],
                  root=tmp_path)
    s = job.run(cfg)
    chase = _history(cfg, s.run_id, "long/chase_band_ratio")
    assert sorted(chase) == [0, 1, 2, 3]
    assert s.best_generation == min(chase, key=chase.get)
    parts = {m: _history(cfg, s.run_id, f"long/{m}_band_ratio") for m in CHASE}
    parts.update({r: _history(cfg, s.run_id, f"long/{r}/feat_sinkhorn_band_ratio")
                  for r in ("predator", "prey")})
    for g, v in chase.items():  # the worst of the metric ratios and both Sinkhorn ratios
        assert v == pytest.approx(max(p[g] for p in parts.values()))
    # each ratio is |policy - expert| / the expert's band, both logged
    for m in CHASE:
        ref = _history(cfg, s.run_id, f"long/expert/{m}")[0]
        band = _history(cfg, s.run_id, f"long/expert/{m}_band")[0]
        pol = _history(cfg, s.run_id, f"long/{m}")
        assert band > 0
        for g in chase:
            assert parts[m][g] == pytest.approx(abs(pol[g] - ref) / band, rel=1e-6)


def test_chase_ratios_known_values_and_a_missing_metric_counts_as_outside(make_cfg):
    tr = job.build(make_cfg(*LONG, "train.num_generations=1"), torch.device("cpu"))
    lo = Evaluator(tr).long
    lo._chase_band = {"polarization": (0.6, 0.1), "contact_rate": (0.05, 0.02)}
    sk = {"long/prey/feat_sinkhorn_band_ratio": 0.9, "long/predator/feat_sinkhorn_band_ratio": 0.4}
    out = lo.chase_ratios({**sk, "long/polarization": 0.55, "long/contact_rate": 0.06})
    assert out["long/polarization_band_ratio"] == pytest.approx(0.5)
    assert out["long/contact_rate_band_ratio"] == pytest.approx(0.5)
    assert out["long/chase_band_ratio"] == pytest.approx(0.9)  # the prey's Sinkhorn is the worst
    out = lo.chase_ratios({**sk, "long/polarization": 0.9, "long/contact_rate": 0.05})
    assert out["long/chase_band_ratio"] == pytest.approx(3.0)  # the school is the worst
    out = lo.chase_ratios({**sk, "long/polarization": math.nan})  # no contact value, polarization NaN
    assert out["long/contact_rate_band_ratio"] == math.inf
    assert out["long/polarization_band_ratio"] == math.inf and out["long/chase_band_ratio"] == math.inf


def test_the_metric_bands_are_the_spread_of_expert_halves_and_reproducible(make_cfg):
    cfg = make_cfg(*LONG, "train.long_eval.episodes=8", "train.num_generations=1")
    tr = job.build(cfg, torch.device("cpu"))
    a = Evaluator(tr).long.metric_bands()
    b = Evaluator(job.build(cfg, torch.device("cpu"))).long.metric_bands()
    assert a == b and set(a) == set(CHASE)
    assert all(band > 0 for _, band in a.values())
    pol = a["polarization"]
    assert 0.0 <= pol[0] <= 1.0 and pol[1] < 1.0  # polarization in [0, 1]; two halves differ less


def test_chase_selection_config_errors_name_the_field(make_cfg):
    with pytest.raises(ValueError, match=r"train.select_on=long/chase needs train.long_eval.chase_metrics"):
        job.run(make_cfg(*LONG, "train.select_on=long/chase", "train.long_eval.chase_metrics=[]",
                         "train.num_generations=1"))
    with pytest.raises(ValueError, match=r"chase_metrics \['pursuit'\] are not among .*polarization"):
        job.run(make_cfg(*LONG, "train.select_on=long/chase",
                         "train.long_eval.chase_metrics=[pursuit,polarization]", "train.num_generations=1"))
    with pytest.raises(ValueError, match=r"chase_splits must be >= 2"):
        job.run(make_cfg(*LONG, "train.long_eval.chase_splits=1", "train.num_generations=1"))
    with pytest.raises(ValueError, match=r"one of \['long/feat_sinkhorn', 'long/chase'\]"):
        job.run(make_cfg(*LONG, "train.select_on=long/polarization", "train.num_generations=1"))


def test_every_generation_is_judged_on_the_same_draws(make_cfg):
    """Common random numbers across generations: the judge takes no generation, and the same
    weights score the same values on every call (so the argmin of select_on compares policies,
    not noise streams), and other weights score other values."""
    tr = job.build(make_cfg(*LONG, "train.num_generations=1"), torch.device("cpu"))
    lo = Evaluator(tr).long
    pols = {r: copy.deepcopy(p) for r, p in tr.rollout_policies().items()}
    a, b = lo.evaluate(pols), lo.evaluate(pols)
    keys = [k for k in a if "sinkhorn" in k or k.endswith(("polarization", "pursuit_alignment_mean"))]
    assert keys and all(a[k] == b[k] for k in keys), [(k, a[k], b[k]) for k in keys if a[k] != b[k]]
    with torch.no_grad():
        for p in pols["prey"].parameters():
            p.add_(0.05 * torch.randn_like(p))
    c = lo.evaluate(pols)
    assert c["long/polarization"] != a["long/polarization"]
