"""The chase ablation's table and figure read back from MLflow (ppgail.analysis.ablation)."""

import pytest

from ppgail.analysis import ablation


def _store(tmp_path):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    c = MlflowClient(tracking_uri=uri)
    exp = c.create_experiment("chase", artifact_location=(tmp_path / "art").as_uri())

    def run(name, seed, lever, metrics, pred_lr=3e-3):
        r = c.create_run(exp, run_name=name, tags={"stage": "gail", "trainer": "es",
                                                    "critic_input": "embedding", "sweep": "chase_ablation"})
        c.log_param(r.info.run_id, "seed", seed)
        c.log_param(r.info.run_id, "lever_name", lever)
        c.log_param(r.info.run_id, "es.predator.lr", pred_lr)
        for k, v in metrics.items():
            c.log_metric(r.info.run_id, k, v)
        c.set_terminated(r.info.run_id)

    def long(src, pursuit, contact):
        return {f"final/long/{src}/pursuit_alignment_mean": pursuit, f"final/long/{src}/contact_rate": contact}

    for seed, exp_p in ((0, 0.6), (1, 0.7)):
        m = {**long("expert", exp_p, 0.05), **long("bc", 0.3, 0.2), **long("gail_last", 0.3 + seed / 10, 0.1),
             **long("gail_best", 0.2, 0.1)}
        run(f"es-bc_kept-s{seed}", seed, "bc_kept", m)
    run("es-none-s0", 0, "none", {**long("expert", 0.6, 0.05), **long("gail_last", 0.05, 0.03)})
    run("es-none-lr-s0", 0, "none", {**long("expert", 0.6, 0.05), **long("gail_last", 0.15, 0.03)})
    run("es-none-s1-not-evaluated", 1, "none", {"perf/gen_seconds": 1.0})
    run("frozen-s0", 0, "bc_kept", {**long("expert", 0.6, 0.05), **long("gail_last", 0.5, 0.1)}, pred_lr=0)
    return uri


def test_run_selection_and_the_fixed_predator_label(tmp_path):
    uri = _store(tmp_path)
    df, _ = ablation.collect([uri], runs=r"^frozen|bc_kept-s1")
    assert set(df["run"]) == {"frozen-s0", "es-bc_kept-s1"}
    assert set(df["config"]) == {"es/bc_kept/predator fixed", "es/bc_kept"}


def test_label_by_run_name_groups_the_seeds_of_one_named_configuration(tmp_path):
    uri = _store(tmp_path)
    df, _ = ablation.collect([uri], runs=r"bc_kept|none-lr", label="run")
    assert set(df["config"]) == {"es-bc_kept", "es-none-lr"}
    tab = ablation.summary(df)
    assert tab.loc[("es-bc_kept last", "mean"), "pursuit_alignment_mean"] == pytest.approx(0.35)
    with pytest.raises(ValueError, match="label must be 'config' or 'run'"):
        ablation.collect([uri], label="seed")


def test_collect_summary_table_and_figure(tmp_path):
    uri = _store(tmp_path)
    df, skipped = ablation.collect([uri])
    assert skipped == ["es-none-s1-not-evaluated"]  # listed, never silently dropped
    assert set(df["config"]) == {"es/bc_kept", "es/none", "es/bc_kept/predator fixed"}
    tab = ablation.summary(df)
    # each seed sits next to its own expert; a row with two seeds also gets their mean
    assert tab.loc[("expert", "0"), "pursuit_alignment_mean"] == pytest.approx(0.6)
    assert tab.loc[("expert", "mean"), "pursuit_alignment_mean"] == pytest.approx(0.65)
    assert tab.loc[("es/bc_kept last", "mean"), "pursuit_alignment_mean"] == pytest.approx(0.35)
    # two runs of one label and seed (something else differed) are kept apart, never averaged
    assert tab.loc[("es/none [es-none-s0] last", "0"), "pursuit_alignment_mean"] == pytest.approx(0.05)
    assert tab.loc[("es/none [es-none-lr-s0] last", "0"), "pursuit_alignment_mean"] == pytest.approx(0.15)
    assert not any(r.startswith("es/none last") for r, _ in tab.index)
    assert list(tab.index.get_level_values(0))[:3] == ["expert", "expert", "expert"]
    md = ablation.markdown(tab)
    assert "| es/bc_kept last | 1 | 0.400 | 0.100 |" in md and md.startswith("| row | seed | pursuit alignment | contact rate |")
    out = tmp_path / "abl.png"
    ablation.main(["--store", uri, "--out", str(out), "--table", str(tmp_path / "t.md"), "--sweep", "chase_ablation"])
    assert out.stat().st_size > 10_000 and (tmp_path / "t.md").read_text() == md


def test_no_evaluated_run_is_an_error_that_says_what_to_run(tmp_path):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'empty.db'}"
    MlflowClient(tracking_uri=uri).search_experiments()
    df, skipped = ablation.collect([uri])
    assert df.empty and skipped == []
    with pytest.raises(ValueError, match="run the evaluate stage"):
        ablation.summary(df)
    with pytest.raises(SystemExit, match="no GAIL run with long-horizon metrics"):
        ablation.main(["--store", uri, "--out", str(tmp_path / "x.png")])


def _evaluated(d, pursuit, goal_met):
    """A minimal evaluate output directory: the tables ppgail.analysis.long_horizon writes."""
    import pandas as pd

    d.mkdir(parents=True)
    srcs = ["expert", "bc", "bc_start", "gail_best", "gail_last", "random"]
    pd.DataFrame({"source": srcs, "pursuit_alignment_mean": [0.65, 0.6, 0.62, pursuit, pursuit, 0.05],
                  "contact_rate": [0.05] * 6}).to_csv(d / "long_horizon_summary.csv", index=False)
    pd.DataFrame({"source": srcs, "metric": "polarization", "mean": 0.6, "std": 0.2, "in_band": 0.7,
                  "se": 0.01}).to_csv(d / "long_horizon.csv", index=False)
    g = [{"source": s, "criterion": "goal", "value": None, "expert": None, "limit": 1, "ratio": 0.9,
          "met": m, "base_met": True, "verdict": "same"}
         for s, m in (("bc", True), ("bc_start", True), ("gail_best", goal_met), ("gail_last", goal_met))]
    pd.DataFrame(g).to_csv(d / "long_horizon_goal.csv", index=False)
    return d


def test_runs_evaluated_without_mlflow_are_read_from_their_directories(tmp_path):
    a = _evaluated(tmp_path / "es34", 0.5, False)
    b = _evaluated(tmp_path / "es35", 0.7, True)
    df = ablation.collect_dirs([f"es/chase_noise@34={a}", f"es/chase_noise@35={b}"])
    assert set(df.config) == {"es/chase_noise"} and set(df.seed) == {34, 35}
    tab = ablation.summary(df)
    assert tab.loc[("es/chase_noise last", "mean"), "pursuit_alignment_mean"] == pytest.approx(0.6)
    assert tab.loc[("es/chase_noise last", "mean"), "goal_met"] == pytest.approx(0.5)  # a share of seeds
    assert tab.loc[("bc_start", "34"), "pursuit_alignment_mean"] == pytest.approx(0.62)  # a reference row
    assert tab.loc[("expert", "35"), "polarization_mean"] == pytest.approx(0.6)
    assert "whole goal met" in ablation.markdown(tab)
    out = tmp_path / "abl.png"
    ablation.main(["--evaluated", f"es/chase_noise@34={a}", "--out", str(out)])
    assert out.stat().st_size > 10_000
    with pytest.raises(ValueError, match="expected CONFIG@SEED=DIR"):
        ablation.collect_dirs([f"es/chase_noise={a}"])
    with pytest.raises(SystemExit, match="nowhere: no long_horizon.csv"):
        ablation.main(["--evaluated", f"es@1={tmp_path / 'nowhere'}", "--out", str(out)])
    with pytest.raises(SystemExit):  # neither --store nor --evaluated
        ablation.main(["--out", str(out)])
