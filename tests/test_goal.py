"""The chase goal's verdicts (ppgail.analysis.goal) on known tables."""

import math

import pandas as pd
import pytest

from ppgail.analysis import goal
from ppgail.config import compose

TOL = {"pursuit_alignment_mean": 0.05, "threatened_escape_alignment_mean": 0.05}
BANDS = ["contact_rate", "nearest_prey_distance_mean"]


def chase_rows(src, pursuit, escape, contact_ratio, dist_ratio):
    rows = [("pursuit_alignment_mean", pursuit, 0.60, 0.02),
            ("threatened_escape_alignment_mean", escape, 0.25, 0.03),
            ("contact_rate", 0.05 + 0.01 * contact_ratio, 0.05, 0.01),
            ("nearest_prey_distance_mean", 4.0 + 0.4 * dist_ratio, 4.0, 0.4),
            ("polarization", 0.1, 0.7, 0.05)]  # not a criterion: never judged
    return [{"source": src, "metric": m, "value": v, "expert": e, "band": b,
             "ratio": abs(v - e) / b, "in_band": abs(v - e) / b <= 1} for m, v, e, b in rows]


def feat_rows(src, pred, prey):
    return [{"source": src, "role": r, "distance": "feat_sinkhorn", "mean": v, "std": 0.0,
             "band_upper": 0.5, "in_band": float(v <= 0.5)} for r, v in (("predator", pred), ("prey", prey))]


@pytest.fixture
def tables():
    chase = pd.DataFrame(chase_rows("bc_start", 0.58, 0.31, 0.5, 1.6)  # escape 0.06 off, far
                         + chase_rows("gail_last", 0.63, 0.27, 0.9, 0.8))
    feat = pd.DataFrame(feat_rows("expert", 0.3, 0.3) + feat_rows("bc_start", 0.4, 0.45)
                        + feat_rows("gail_last", 0.45, 0.6))  # the prey's Sinkhorn out
    return chase, feat


def test_goal_table_known_values(tables):
    chase, feat = tables
    g = goal.goal_table(chase, feat, TOL, BANDS, ["predator", "prey"]).set_index(["source", "criterion"])
    assert g.ratio[("bc_start", "pursuit_alignment_mean")] == pytest.approx(0.02 / 0.05)
    assert g.ratio[("bc_start", "threatened_escape_alignment_mean")] == pytest.approx(0.06 / 0.05)
    assert not g.met[("bc_start", "threatened_escape_alignment_mean")]
    assert g.ratio[("bc_start", "nearest_prey_distance_mean")] == pytest.approx(1.6)
    assert g.ratio[("gail_last", "prey/feat_sinkhorn")] == pytest.approx(1.2)
    assert g.limit[("gail_last", "contact_rate")] == pytest.approx(0.01)
    assert ("gail_last", "polarization") not in g.index  # reported in the chase csv only
    assert not g.met[("gail_last", "goal")] and g.ratio[("gail_last", "goal")] == pytest.approx(1.2)
    assert not g.met[("bc_start", "goal")] and g.ratio[("bc_start", "goal")] == pytest.approx(1.6)
    assert "expert" not in set(g.index.get_level_values(0))


def test_against_the_base(tables):
    chase, feat = tables
    g = goal.against(goal.goal_table(chase, feat, TOL, BANDS, ["predator", "prey"]), "bc_start")
    v = g[g.source == "gail_last"].set_index("criterion").verdict
    assert v["threatened_escape_alignment_mean"] == "better"
    assert v["nearest_prey_distance_mean"] == "better"
    assert v["prey/feat_sinkhorn"] == "worse"
    assert v["pursuit_alignment_mean"] == "same" and v["goal"] == "same"  # both miss the goal
    assert (g[g.source == "bc_start"].verdict == "same").all()
    assert goal.against(g.drop(columns=["base_met", "verdict"]), "bc").equals(
        g.drop(columns=["base_met", "verdict"]))  # no such base: unchanged
    text = goal.goal_text(g, "bc_start")
    assert "- gail_last: better than bc_start on ['threatened_escape_alignment_mean', " \
           "'nearest_prey_distance_mean']; worse on ['prey/feat_sinkhorn']" in text
    assert "MISSED (1.20)" in text


def test_a_perfect_source_meets_everything():
    chase = pd.DataFrame(chase_rows("twin", 0.60, 0.25, 0.0, 0.0))
    feat = pd.DataFrame(feat_rows("twin", 0.2, 0.2))
    g = goal.goal_table(chase, feat, TOL, BANDS, ["predator", "prey"])
    assert g.met.all() and g.ratio.max() == pytest.approx(0.4)


def test_prey_only_goal_is_the_sinkhorn():
    feat = pd.DataFrame([r for r in feat_rows("expert", 0.3, 0.3) + feat_rows("gail_last", 0.4, 0.6)
                         if r["role"] == "prey"])
    for chase in (pd.DataFrame(), pd.DataFrame(columns=["source", "metric", "value", "expert",
                                                        "band", "ratio", "in_band"])):
        g = goal.goal_table(chase, feat, TOL, BANDS, ["prey"])
        assert list(g.criterion) == ["prey/feat_sinkhorn", "goal"] and set(g.source) == {"gail_last"}
        assert g.ratio.tolist() == pytest.approx([1.2, 1.2]) and not g.met.any()


def test_sustained_points_and_shares():
    snaps = {g: None for g in (10, 50, 52, 54, 56, 60, 64)}
    assert goal.last_points(snaps, 64, 0.2) == [52, 54, 56, 60]  # >= 51.2, < 64 (last.pt)
    assert goal.last_points(snaps, 64, 1.0) == [10, 50, 52, 54, 56, 60]
    one = pd.DataFrame([{"criterion": "contact_rate", "value": 0.0, "expert": 0.0, "limit": 1.0,
                         "ratio": r, "met": r <= 1} for r in (0.5,)]
                       + [{"criterion": "goal", "value": math.nan, "expert": math.nan,
                           "limit": 1.0, "ratio": 0.5, "met": True}])
    bad = one.assign(ratio=[1.5, 1.5], met=[False, False])
    tab = goal.sustained_table({60: bad, 52: one, 64: one})
    assert list(tab.generation) == [52, 52, 60, 60, 64, 64]
    assert goal.sustained_shares(tab) == {"contact_rate": pytest.approx(2 / 3),
                                          "goal": pytest.approx(2 / 3)}
    assert goal.sustained_table({}).empty


def test_settings_are_checked(tmp_path):
    tol, bands, share = goal.settings(compose([], root=tmp_path))
    assert tol == TOL and bands == BANDS and share == 0.2
    with pytest.raises(ValueError, match=r"evaluate.goal.tolerance: .*pursuit_alignment_mean"):
        goal.settings(compose(["evaluate.goal.tolerance.pursuit_alignment_mean=0"], root=tmp_path))
    with pytest.raises(ValueError, match=r"evaluate.goal.last_share must be in \(0, 1\], got 1.5"):
        goal.settings(compose(["evaluate.goal.last_share=1.5"], root=tmp_path))


def test_goal_seeds_script(tables, tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "goal_seeds", Path(__file__).parents[1] / "scripts" / "goal_seeds.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    chase, feat = tables
    g = goal.goal_table(chase, feat, TOL, BANDS, ["predator", "prey"])
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
    g.to_csv(a / "long_horizon_goal.csv", index=False)
    perfect = goal.goal_table(pd.DataFrame(chase_rows("gail_last", 0.6, 0.25, 0, 0)),
                              pd.DataFrame(feat_rows("gail_last", 0.1, 0.1)), TOL, BANDS,
                              ["predator", "prey"])
    perfect.to_csv(b / "long_horizon_goal.csv", index=False)
    sus = goal.sustained_table({52: perfect.drop(columns="source"),
                                64: g[g.source == "gail_last"].drop(columns="source")})
    sus.to_csv(b / "long_horizon_sustained.csv", index=False)
    assert mod.main([f"s1={a}", f"s2={b}"]) == 0
    text = capsys.readouterr().out
    assert "| s1 | misses threatened_escape_alignment_mean, nearest_prey_distance_mean | n/a | " \
           "misses prey/feat_sinkhorn | no snapshots |" in text
    assert "| s2 | n/a | n/a | met | 0.50 of 2 points (gen 52–64) |" in text
    assert "bc_start 0 of 2, gail_best 0 of 2, gail_last 1 of 2" in text
    assert mod.main([f"s1={a}", f"s2={b}", "--plot", str(tmp_path / "g.png")]) == 0
    assert (tmp_path / "g.png").stat().st_size > 5000
    with pytest.raises(SystemExit):
        mod.main([f"s3={tmp_path / 'none'}"])
    assert "s3: no " in capsys.readouterr().err


@pytest.mark.slow
def test_snapshots_of_a_run_and_a_fresh_start_clears_them(tmp_path):
    """train.snapshot_every keeps the rollout policies every k generations (the last one equals
    last.pt's); a fresh run in the same folder removes snapshots it did not write."""
    import torch

    from ppgail.models.checkpoint import load_checkpoint
    from ppgail.stages import gail
    from ppgail.train.run_state import snapshot_paths

    torch.set_num_threads(1)
    cfg = compose(["debug=tiny", "tracker=none", "train.snapshot_every=2"], root=tmp_path)
    rdir = gail.run_dir(cfg)
    (rdir / "snapshots").mkdir(parents=True)
    (rdir / "snapshots" / "g000099.pt").write_bytes(b"stale")
    s = gail.run(cfg)
    assert s.generations == 3 and list(snapshot_paths(rdir)) == [2]
    snap = load_checkpoint(snapshot_paths(rdir)[2], None)
    assert snap["meta"]["kind"] == "gail_snapshot" and snap["state"]["generation"] == 2
    cfg4 = compose(["debug=tiny", "tracker=none", "train.snapshot_every=1"], root=tmp_path)
    assert gail.run_dir(cfg4) == rdir  # the setting is not part of the run key
    gail.run(cfg4)
    paths = snapshot_paths(rdir)
    assert list(paths) == [1, 2, 3]
    last = load_checkpoint(rdir / "last.pt", None)["state"]
    end = load_checkpoint(paths[3], None)["state"]["policies"]
    from ppgail.models.checkpoint import rollout_weights

    for r in end:
        sd = rollout_weights(last, r)
        assert set(sd) == set(end[r]) and all(torch.equal(sd[k], end[r][k]) for k in sd), r
    # the prey-only expert's held-out "sustained": the prey's Sinkhorn at snapshots 1, 2, last.pt
    from ppgail.stages import evaluate

    ev = compose(["debug=tiny", "tracker=none", "evaluate.sections=[long_horizon]",
                  "evaluate.horizon=10", "evaluate.horizon_episodes=4", "evaluate.feature_repeats=2",
                  "evaluate.feature_points=200", "evaluate.goal.last_share=1.0",
                  f"checkpoint={rdir}"], root=tmp_path)
    res = evaluate.run(ev)
    sus = pd.read_csv(res.out_dir / "long_horizon_sustained.csv")
    assert sorted(sus.generation.unique()) == [1, 2, 3]
    assert set(sus.criterion) == {"prey/feat_sinkhorn", "goal"}
    assert res.metrics["final/sustained/points"] == 3
    # checkpoint=<a snapshot file>: the snapshot is a source of its own, beside the run's best/last
    from ppgail.data.tensors import load_dataset

    ds = load_dataset(cfg.paths.tensors, "cpu")
    _, sources, _, skipped = evaluate.policy_sets(ev, ds, paths[2], "cpu")
    assert {"gail_g000002", "gail_best", "gail_last"} <= set(sources) and not {"gail_best", "gail_last"} & set(skipped)
    snap2 = load_checkpoint(paths[2], None)["state"]["policies"]["prey"]
    assert all(torch.equal(sources["gail_g000002"]["prey"].state_dict()[k], v) for k, v in snap2.items())
    assert not all(torch.equal(sources["gail_last"]["prey"].state_dict()[k], v) for k, v in snap2.items())
    at_last = evaluate.policy_sets(ev, ds, rdir / "last.pt", "cpu")[1]
    assert "gail_last" in at_last and not any(k.startswith("gail_g") for k in at_last)


def test_labelled_outputs_name_the_bad_argument(tmp_path):
    from ppgail.analysis.runs import EvaluateError, labelled_outputs

    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "long_horizon_goal.csv").write_text("source\n")
    assert labelled_outputs([f"s1={tmp_path / 'a'}"], "long_horizon_goal.csv") == {
        "s1": tmp_path / "a" / "long_horizon_goal.csv"}
    with pytest.raises(EvaluateError, match="'nolabel': expected LABEL=DIR"):
        labelled_outputs(["nolabel"], "long_horizon_goal.csv")
    with pytest.raises(EvaluateError, match=r"s2: no .*b/long_horizon_paired.csv"):
        labelled_outputs([f"s2={tmp_path / 'b'}"], "long_horizon_paired.csv")


def test_the_online_source_is_last_pt_s_online_weights_not_the_ema(tmp_path):
    """``evaluate.online``: a ``gail_online`` source with the weights the trainer updated, beside
    ``gail_last`` (the EMA's, which the run rolls out and its snapshots hold)."""
    import torch

    from ppgail.data.tensors import load_dataset
    from ppgail.models.checkpoint import load_checkpoint, load_policies
    from ppgail.stages import evaluate, gail

    torch.set_num_threads(1)
    ov = ["debug=tiny", "tracker=none", "lever=none", "trainer=es", "stabiliser=[ema]",
          "stabiliser.ema.start=1", "stabiliser.ema.every=1"]
    cfg = compose(ov, root=tmp_path)
    gail.run(cfg)
    last = gail.run_dir(cfg) / "last.pt"
    ds = load_dataset(cfg.paths.tensors, "cpu")
    ema, online = (load_policies(last, ds, cfg.policy, online=o)[0]["prey"] for o in (False, True))
    saved = load_checkpoint(last, None)["state"]["policies"]["prey"]
    assert all(torch.equal(online.state_dict()[k], v) for k, v in saved.items())  # the online weights
    assert not torch.equal(ema.get_flat("pin"), online.get_flat("pin"))  # the EMA holds an average
    ev = compose([*ov, "evaluate.sections=[long_horizon]", "evaluate.horizon=10", "evaluate.horizon_episodes=4",
                  "evaluate.feature_repeats=2", "evaluate.feature_points=200", "evaluate.online=true",
                  f"checkpoint={gail.run_dir(cfg)}"], root=tmp_path)
    lh = pd.read_csv(evaluate.run(ev).out_dir / "long_horizon.csv").set_index(["source", "metric"])["mean"]
    assert lh["gail_online"].to_dict() != lh["gail_last"].to_dict()
    assert set(lh["gail_online"].index) == set(lh["gail_last"].index)
    off = compose([*ov, "evaluate.sections=[long_horizon]", f"checkpoint={gail.run_dir(cfg)}"], root=tmp_path)
    assert "gail_online" not in evaluate.policy_sets(off, ds, last, "cpu")[1]  # off by default
