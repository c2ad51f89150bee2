"""The in-run long-horizon curves of several runs and stores (ppgail.analysis.long_curves)."""

import pytest

from ppgail.analysis import long_curves


def _store(tmp_path, name):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / (name + '.db')}"
    c = MlflowClient(tracking_uri=uri)
    exp = c.create_experiment("chase", artifact_location=(tmp_path / f"art-{name}").as_uri())
    return uri, c, exp


def _run(c, exp, name, curve, expert, frozen_at=None, stage="gail"):
    r = c.create_run(exp, run_name=name, tags={"stage": stage})
    rid = r.info.run_id
    c.log_metric(rid, "long/expert/polarization", expert, step=0)
    for g, v in enumerate(curve):
        step = 10 * g
        c.log_metric(rid, "long/polarization", v, step=step)
        c.log_metric(rid, "long/prey/feat_sinkhorn_band_ratio", 1.0 + v, step=step)
        if frozen_at is not None:
            c.log_metric(rid, "long/prey/frozen", float(step >= frozen_at), step=step)
            c.log_metric(rid, "long/predator/frozen", 0.0, step=step)
    c.set_terminated(rid)


def test_curves_of_two_stores_with_experts_and_the_stop(tmp_path):
    a, ca, ea = _store(tmp_path, "s0")
    b, cb, eb = _store(tmp_path, "s1")
    _run(ca, ea, "frz-s0", [0.8, 0.7, 0.6], 0.65, frozen_at=20)
    _run(ca, ea, "other-s0", [0.1], 0.65)
    _run(ca, ea, "frz-off-s0", [], 0.5)  # logged its expert only: still a run with long/*
    cb.set_terminated(cb.create_run(eb, run_name="frz-nolong-s1", tags={"stage": "gail"}).info.run_id)
    _run(cb, eb, "frz-s1", [0.9, 0.4], 0.6)
    _run(cb, eb, "frz-bc", [0.9], 0.6, stage="bc")
    df, skipped = long_curves.collect([a, b], runs="^frz")
    assert skipped == ["frz-nolong-s1"]
    assert set(df["run"]) == {"frz-s0", "frz-off-s0", "frz-s1"}
    s0 = df[df["run"] == "frz-s0"]
    pol = s0[s0["curve"] == "polarization"].sort_values("step")
    assert list(pol["step"]) == [0, 10, 20] and list(pol["value"]) == pytest.approx([0.8, 0.7, 0.6])
    assert float(s0[s0["curve"] == "expert/polarization"]["value"].iloc[0]) == pytest.approx(0.65)
    assert list(s0[s0["curve"] == "frozen/prey"]["step"]) == [20]  # the first step it was 1
    assert s0[s0["curve"] == "frozen/predator"].empty               # never stopped
    assert df[(df["run"] == "frz-s1") & df["curve"].str.startswith("frozen/")].empty
    out = tmp_path / "curves.png"
    long_curves.main(["--store", a, "--store", b, "--runs", "^frz", "--out", str(out)])
    assert out.stat().st_size > 10_000


def test_no_run_with_curves_is_an_error_naming_the_store(tmp_path):
    a, ca, ea = _store(tmp_path, "s0")
    _run(ca, ea, "frz-s0", [0.8], 0.65)
    with pytest.raises(SystemExit, match=r"no GAIL run with long/\* curves in .*s0.db.* matching --runs '\^x'"):
        long_curves.main(["--store", a, "--runs", "^x", "--out", str(tmp_path / "x.png")])
