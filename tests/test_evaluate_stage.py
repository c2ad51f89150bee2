"""The evaluate stage end to end on a tiny GAIL run (debug=tiny), and checkpoint lookup."""

import copy
import re
from pathlib import Path

import cv2
import pandas as pd
import pytest
import torch

from ppgail.config import compose
from ppgail.data.schema import read_tracks
from ppgail.stages import evaluate, gail

EXPERT = ("expert=couzin_predator_prey", "lever=chase")  # the settings these tests were written for (no set noise)
SMALL = ["evaluate.mc_samples=40", "evaluate.leadership_steps=4", "evaluate.movie_steps=12",
         "evaluate.map_grid=9", "evaluate.map_dirs=4", "evaluate.episodes=3",
         "evaluate.cluster_points=200", "evaluate.horizon=20", "evaluate.horizon_episodes=4",
         "evaluate.feature_repeats=3", "evaluate.feature_points=300"]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("evaluate")


def at(root, *overrides):
    """The tiny debug config rooted at ``root`` (shared by the tests of this module)."""
    return compose(["debug=tiny", "tracker=none", *overrides], root=root)


@pytest.fixture(scope="module")
def trained(root):
    torch.set_num_threads(1)
    return gail.run(at(root, *EXPERT, "train.snapshot_every=1"))  # not in the run key


@pytest.mark.slow
def test_evaluate_writes_summary_and_figures(root, trained):
    assert Path(trained.run_dir) == gail.run_dir(at(root, *EXPERT))  # snapshot_every: same run
    cfg = at(root, *EXPERT, *SMALL, "evaluate.goal.last_share=1.0")
    res = evaluate.run(cfg)  # neither run_id nor checkpoint: the latest finished GAIL run
    assert res.checkpoint == Path(trained.run_dir) / "best.pt"
    assert res.out_dir == Path(cfg.paths.evaluate)
    text = res.summary.read_text()
    links = set(re.findall(r"\]\(([^)]+)\)", text))
    for name in ("compare.png", "compare.csv", "maps_predator.png", "maps_prey.png",
                 "maps_prey_predator.png", "prediction_prey.png", "prediction_fan.png",
                 "prediction_gail_prey.csv", "leadership.png", "leadership_gail.mp4",
                 "clusters_scree.png", "movie.mp4", "flee.csv", "flee.png"):
        assert name in links, f"summary.md does not link {name}"
    for name in links:
        assert (res.out_dir / name).stat().st_size > 0, name
    for p in res.out_dir.glob("*.png"):
        img = cv2.imread(str(p))
        assert img is not None and min(img.shape[:2]) > 100, p.name
    cap = cv2.VideoCapture(str(res.out_dir / "movie.mp4"))
    assert cap.get(cv2.CAP_PROP_FRAME_COUNT) >= 4
    cap.release()
    # appendix E table: one row per window frame, step 0 error-free
    tab = pd.read_csv(res.out_dir / "prediction_gail_prey.csv")
    assert len(tab) == int(cfg.windows.length)
    assert tab.position_error_mean.iloc[0] == 0 and tab.heading_error_mean_deg.iloc[0] == 0
    comp = pd.read_csv(res.out_dir / "compare.csv")
    assert {"expert", "gail", "couzin"} <= set(comp.source)
    # the table and the logged metrics agree row by row (a fraction of steps, NaN-free for
    # the expert itself)
    assert comp[comp.source == "expert"].in_band.notna().all()
    for row in comp.itertuples():
        key = f"eval_final/{row.source}/{row.metric}_in_band"
        if key in res.metrics:
            assert res.metrics[key] == pytest.approx(row.in_band, abs=1e-5, nan_ok=True), key  # csv: 6 d.p.
    assert any(k.endswith("_in_band") for k in res.metrics)
    for k in ("eval_final/gail/polarization_mean", "eval_final/couzin/escape_alignment_in_band",
              "eval_final/prediction/random/prey/position_error_final"):
        assert k in res.metrics
    # the predator-prey default starts GAIL from BC, so its BC policies are a source of their own
    assert "bc" not in res.skipped
    # long horizon: every source, the stated horizon, metrics, figures, tracks tables
    assert "Long-horizon comparison (20 steps, held-out initial states)" in text
    assert "Couzin model" in text
    for name in ("long_pursuit.png", "long_pursuit_alignment.png", "long_horizon.csv",
                 "long_threatened_escape_alignment.png", "tracks/gail_last.parquet",
                 "long_horizon_paired.csv", "long_paired.png", "long_horizon_chase.csv"):
        assert name in links, f"summary.md does not link {name}"
    assert "Paired against `bc`" in text and re.search(r"gail_best: \d+ closer / \d+ tie / \d+ further", text)
    lt = pd.read_csv(res.out_dir / "long_horizon.csv")
    assert set(lt.source) == {"expert", "gail_best", "gail_last", "bc", "random"}
    assert {"pursuit_alignment", "threatened_escape_alignment", "contact", "polarization",
            "predator_turn_rate", "prey_nn_distance"} <= set(lt.metric)
    feat = pd.read_csv(res.out_dir / "long_horizon_features.csv")
    assert set(feat.distance) == {"feat_sinkhorn", "feat_energy"}
    assert set(feat.role) == {"predator", "prey"} and (feat.repeats == 3).all()
    assert res.metrics["final/long/horizon"] == 20
    # per channel: every source and channel, the reference at 0 against itself
    marg = pd.read_csv(res.out_dir / "long_horizon_marginals.csv")
    assert set(marg.source) == set(lt.source)
    assert set(marg[marg.role == "predator"].feature) >= {"speed", "turn", "prey_dist"}
    assert (marg[marg.source == "expert"].w1 == 0).all() and (marg.w1 >= 0).all()
    for name in ("long_marginals.png", "long_turns.png", "long_horizon_marginals.csv"):
        assert name in links, f"summary.md does not link {name}"
    assert "- gail_last: predator `" in text
    for k in ("final/long/gail_best/pursuit_alignment_mean", "final/long/random/contact_rate",
              "final/long/expert/prey/feat_sinkhorn_mean",
              "final/long/gail_last/predator/feat_energy_in_band"):
        assert k in res.metrics, k
    # the goal per source, and held-out "sustained": snapshots 1, 2 and last.pt (generation 3)
    goals = pd.read_csv(res.out_dir / "long_horizon_goal.csv")
    assert set(goals.source) == {"gail_best", "gail_last", "bc", "random"}
    assert list(goals[goals.source == "bc"].criterion) == [
        "pursuit_alignment_mean", "threatened_escape_alignment_mean", "contact_rate",
        "nearest_prey_distance_mean", "predator/feat_sinkhorn", "prey/feat_sinkhorn", "goal"]
    sus = pd.read_csv(res.out_dir / "long_horizon_sustained.csv")
    assert sorted(sus.generation.unique()) == [1, 2, 3]
    last = goals[goals.source == "gail_last"].set_index("criterion")
    end = sus[sus.generation == 3].set_index("criterion")
    assert (end.ratio - last.ratio).abs().max() == pytest.approx(0.0, abs=1e-5)
    share = sus[sus.criterion == "goal"].met.mean()
    assert res.metrics["final/sustained/goal_share"] == pytest.approx(share)
    assert res.metrics["final/sustained/points"] == 3
    for name in ("long_horizon_goal.csv", "long_horizon_sustained.csv", "long_sustained.png"):
        assert name in links, f"summary.md does not link {name}"
    assert "Sustained over the last part of training" in text
    for src in ("expert", "gail_best", "gail_last", "bc", "random"):
        df, meta = read_tracks(res.out_dir / "tracks" / f"{src}.parquet")
        assert df.recording.nunique() == 4 and df.frame.max() == 20
        assert meta["evaluate"]["source"] == src and meta["evaluate"]["horizon"] == 20
        assert {m["source"] for m in meta["recordings"].values()} == {src}


def test_long_horizon_with_bc_and_bad_radius(root, trained):
    """The stage's policy sets (best, last, BC, random) through the long-horizon section only."""
    from ppgail.analysis import long_horizon
    from ppgail.analysis.report import Context, Outputs
    from ppgail.data.tensors import load_dataset
    from ppgail.sim.arena import Arena
    from ppgail.stages import bc
    from ppgail.tracking import make_tracker

    bc.run(at(root, *EXPERT))
    cfg = at(root, *EXPERT, *SMALL, "evaluate.horizon=8")
    ds = load_dataset(cfg.paths.tensors)
    ckpt = Path(trained.run_dir) / "last.pt"
    named, sources, meta, skipped = evaluate.policy_sets(cfg, ds, ckpt, torch.device("cpu"))
    assert set(named) == {"gail", "bc"} and not skipped
    assert list(sources) == ["gail_best", "gail_last", "bc", "random"]
    assert sources["gail_last"] is named["gail"] and meta["kind"] == "gail"
    arena = Arena.from_cfg(cfg.env, int(ds.n_prey), int(ds.n_predators))
    out = Outputs(root / "lh", make_tracker(cfg))
    ctx = Context(cfg, ds, arena, named, "arena units", torch.device("cpu"), sources)
    # common random numbers: a second source with BC's weights gives BC's rollouts exactly
    twin = {**sources, "bc_again": {r: copy.deepcopy(p) for r, p in sources["bc"].items()}}
    ctx = Context(cfg, ds, arena, named, "arena units", torch.device("cpu"), twin)
    long_horizon.report(ctx, out)
    lt = pd.read_csv(root / "lh" / "long_horizon.csv")
    assert set(lt.source) == {"expert", "gail_best", "gail_last", "bc", "random", "bc_again"}
    assert "final/long/bc/pursuit_alignment_mean" in out.metrics
    assert out.metrics["final/long/horizon"] == 8
    a, b = (read_tracks(root / "lh" / "tracks" / f"{s}.parquet")[0] for s in ("bc", "bc_again"))
    assert a[["x", "y"]].equals(b[["x", "y"]])
    assert not a[["x", "y"]].equals(read_tracks(root / "lh" / "tracks" / "gail_last.parquet")[0][["x", "y"]])
    # paired against BC (no bc_start here): the twin ties at exactly 0, every metric has a row
    pair = pd.read_csv(root / "lh" / "long_horizon_paired.csv")
    assert set(pair.source) == {"gail_best", "gail_last", "random", "bc_again"}
    assert (pair.base == "bc").all() and set(pair.metric) == set(lt.metric)
    tw = pair[pair.source == "bc_again"]
    assert (tw.gain.fillna(0) == 0).all() and (tw.verdict == "tie").all()
    assert "final/long/gail_best/pursuit_alignment_gain_lo" in out.metrics
    # the chase metrics against the expert's half-split band on the same starts
    ch = pd.read_csv(root / "lh" / "long_horizon_chase.csv")
    assert set(ch.source) == {"gail_best", "gail_last", "bc", "random", "bc_again"}
    assert {"contact_rate", "nearest_prey_distance_mean", "polarization"} <= set(ch.metric)
    assert (ch.band > 0).all() and (ch.in_band == (ch.ratio <= 1)).all()
    assert ch.expert.nunique() == ch.metric.nunique()  # one reference value per metric
    twin = ch.set_index(["source", "metric"]).ratio
    for m in ch.metric.unique():
        assert twin[("bc_again", m)] == pytest.approx(twin[("bc", m)], nan_ok=True)
    assert out.metrics["final/long/bc/nearest_prey_distance_mean_band_ratio"] == pytest.approx(
        float(twin[("bc", "nearest_prey_distance_mean")]))
    assert (root / "lh" / "long_paired.png").stat().st_size > 0
    # read back from the directory (runs evaluated with tracker=none), the logged metrics return
    back = long_horizon.read_metrics(root / "lh")
    logged = {k: v for k, v in out.metrics.items() if k.startswith(("final/long/", "final/goal/", "final/sustained/"))
              and k not in ("final/long/horizon", "final/long/threat_radius", "final/long/contact_distance")}
    assert set(back) == set(logged)
    assert all(back[k] == pytest.approx(v, rel=1e-4, abs=1e-9, nan_ok=True) for k, v in logged.items())
    with pytest.raises(FileNotFoundError, match="no long_horizon.csv"):
        long_horizon.read_metrics(root)
    # snapshots are judged as the sources: one with last.pt's weights scores as gail_last,
    # one with BC's as bc (the same starts, noise draws, bands and splits); last.pt closes
    goals = pd.read_csv(root / "lh" / "long_horizon_goal.csv")
    assert {"base_met", "verdict"} <= set(goals.columns) and set(goals.verdict) <= {"better", "worse", "same"}
    assert (goals[goals.source == "bc_again"].verdict == "same").all()
    snaps = {5: {r: copy.deepcopy(p) for r, p in sources["gail_last"].items()},
             7: {r: copy.deepcopy(p) for r, p in sources["bc"].items()}}
    sctx = Context(cfg, ds, arena, named, "arena units", torch.device("cpu"), sources, snaps, 9)
    long_horizon.report(sctx, out)
    sus = pd.read_csv(root / "lh" / "long_horizon_sustained.csv")
    goals = pd.read_csv(root / "lh" / "long_horizon_goal.csv").set_index(["source", "criterion"])
    assert sorted(sus.generation.unique()) == [5, 7, 9]
    for gen, src in ((5, "gail_last"), (7, "bc"), (9, "gail_last")):
        for row in sus[sus.generation == gen].itertuples():
            assert row.ratio == pytest.approx(goals.ratio[(src, row.criterion)], abs=1e-5,
                                              nan_ok=True), (gen, row.criterion)
            assert row.met == goals.met[(src, row.criterion)]
    want = (2 * goals.met[("gail_last", "goal")] + goals.met[("bc", "goal")]) / 3
    assert out.metrics["final/sustained/goal_share"] == pytest.approx(want)
    with pytest.raises(ValueError, match=r"evaluate.paired_base='bc_start'.*policy sources"):
        long_horizon.report(Context(at(root, *EXPERT, *SMALL, "evaluate.paired_base=bc_start"),
                                    ds, arena, named, "arena units", torch.device("cpu"),
                                    sources), out)
    # evaluate.role_swap: last.pt's prey with the BC predator, and the other way round
    swap = at(root, *EXPERT, *SMALL, "evaluate.horizon=8", "evaluate.role_swap=true")
    _, sw, _, sk = evaluate.policy_sets(swap, ds, ckpt, torch.device("cpu"))
    assert list(sw)[-2:] == ["bc_predator_gail_prey", "gail_predator_bc_prey"] and not sk
    assert sw["bc_predator_gail_prey"]["predator"] is sw["bc"]["predator"]
    assert sw["bc_predator_gail_prey"]["prey"] is sw["gail_last"]["prey"]
    assert sw["gail_predator_bc_prey"]["predator"] is sw["gail_last"]["predator"]
    long_horizon.report(Context(swap, ds, arena, named, "arena units", torch.device("cpu"), sw), out)
    assert "final/long/gail_predator_bc_prey/contact_rate" in out.metrics
    # evaluate.expert_swap: last.pt's prey against the Couzin predator rule, and the other way
    ex = at(root, *EXPERT, *SMALL, "evaluate.horizon=8", "evaluate.expert_swap=true")
    long_horizon.report(Context(ex, ds, arena, named, "arena units", torch.device("cpu"),
                                sources), out)
    for src in ("expert_predator_gail_prey", "gail_predator_expert_prey"):
        assert f"final/long/{src}/pursuit_alignment_mean" in out.metrics
    assert "expert_swap" not in out.skipped
    lt = pd.read_csv(root / "lh" / "long_horizon.csv")
    assert {"expert_predator_gail_prey", "gail_predator_expert_prey"} <= set(lt.source)
    # train.start_scale (the run's, via the checkpoint's config): BC with that noise, GAIL's start
    st = at(root, *EXPERT, *SMALL, "train.start_scale={predator: 0.3}")
    _, ss, _, _ = evaluate.policy_sets(st, ds, ckpt, torch.device("cpu"))
    assert list(ss) == ["gail_best", "gail_last", "bc", "bc_start", "random"]
    t, idx = ds.roles["predator"], ds.split["train"]
    x, m = t.x[idx][..., :-1], t.mask[idx]
    valid = t.agent_mask[idx] & m.any(-1)
    with torch.no_grad():
        for src, want in (("bc_start", 0.3), ("bc", None)):
            _, scale = ss[src]["predator"].distribution(x, m)
            if want is not None:
                assert scale[valid].mean().item() == pytest.approx(want, rel=0.02)
            else:  # BC itself is untouched
                assert scale[valid].mean().item() != pytest.approx(0.3, rel=0.02)
        assert torch.equal(ss["bc_start"]["predator"](x, m, deterministic=True),
                           ss["bc"]["predator"](x, m, deterministic=True))
    assert ss["bc_start"]["prey"] is not ss["bc"]["prey"]
    # evaluate.start_scales: BC at other noises, one source each (the train node stays the run's)
    ns = at(root, *EXPERT, *SMALL, "evaluate.start_scales=[{prey: 0.4},{predator: 0.3, prey: 0.6}]")
    _, sn, _, _ = evaluate.policy_sets(ns, ds, ckpt, torch.device("cpu"))
    assert list(sn)[-3:] == ["bc_noise_prey0.4", "bc_noise_predator0.3_prey0.6", "random"]
    tp, ip = ds.roles["prey"], ds.split["train"]
    xp, mp = tp.x[ip][..., :-1], tp.mask[ip]
    vp = tp.agent_mask[ip] & mp.any(-1)
    with torch.no_grad():
        for src, want in (("bc_noise_prey0.4", 0.4), ("bc_noise_predator0.3_prey0.6", 0.6)):
            assert sn[src]["prey"].distribution(xp, mp)[1][vp].mean().item() == pytest.approx(want, rel=0.02)
            assert torch.equal(sn[src]["prey"](xp, mp, deterministic=True),
                               sn["bc"]["prey"](xp, mp, deterministic=True))
        assert sn["bc_noise_predator0.3_prey0.6"]["predator"].distribution(x, m)[1][valid].mean().item() \
            == pytest.approx(0.3, rel=0.02)
    assert evaluate.noise_sources(None) == {}
    for bad_spec in ({"prey": 1.0}, [{"prey": -1.0}], [{}], [{"prey": True}]):
        with pytest.raises(ValueError, match="evaluate.start_scales"):
            evaluate.noise_sources(bad_spec)
    bad = at(root, *EXPERT, *SMALL, "evaluate.horizon=8", "evaluate.threat_radius=0")
    with pytest.raises(ValueError, match="evaluate.threat_radius"):
        long_horizon.report(Context(bad, ds, arena, named, "arena units", torch.device("cpu"),
                                    sources), out)


def test_locate_checkpoint(root, trained, tmp_path):
    rdir = Path(trained.run_dir)
    ckpt, run_id = evaluate.locate(at(root, *EXPERT, f"checkpoint={rdir}", "evaluate.which=last"))
    assert ckpt == rdir / "last.pt" and run_id == trained.run_id
    assert evaluate.locate(at(root, *EXPERT, f"checkpoint={rdir / 'best.pt'}"))[0] == rdir / "best.pt"
    with pytest.raises(evaluate.EvaluateError, match="no such file"):
        evaluate.locate(at(root, *EXPERT, f"checkpoint={tmp_path / 'nope.pt'}"))
    with pytest.raises(evaluate.EvaluateError, match="no finished GAIL run"):
        evaluate.locate(at(root, "expert=couzin_prey"))
    with pytest.raises(evaluate.EvaluateError, match="which"):
        evaluate.locate(at(root, *EXPERT, "evaluate.which=middle"))


def test_unknown_evaluate_section_is_named():
    from ppgail.stages.evaluate import EvaluateError, selected_sections

    assert [m.__name__.rsplit(".", 1)[1] for m in selected_sections(compose(["evaluate.sections=[long_horizon]"]))] == ["long_horizon"]
    with pytest.raises(EvaluateError, match=r"unknown section\(s\) \['nope'\]"):
        selected_sections(compose(["evaluate.sections=[nope]"]))


def test_critic_probe_script_reads_a_run(root, trained, tmp_path, capsys):
    """scripts/critic_probe.py on the tiny run: the relational predator critic's scores,
    gradients and partial dependence, and its figure; a critic on the embedding is refused."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "critic_probe", Path(__file__).parents[1] / "scripts" / "critic_probe.py")
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    out = tmp_path / "pd.png"
    assert probe.main([f"tiny={trained.run_dir}", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"expert +n= *\d+ score [+-]\d", text) and "last " in text
    assert "partial dependence on range" in text and out.stat().st_size > 0
    with pytest.raises(SystemExit, match="critic.input=embedding"):
        probe.main([f"tiny={trained.run_dir}", "--role", "prey"])
