"""``bc.attack_share``: the BC loss stratified over attack frames (predator within
``bc.attack_radius`` of the focal prey): gradient, early-stopping criterion, fingerprint, errors."""

import copy

import pytest
import torch

from ppgail.data.fingerprint import expected
from ppgail.models.critic import stratified_masked_mean
from ppgail.stages import gail as job
from ppgail.train.bc import AttackFrames, attack_frames, fit_bc, target_actions

PP = ["expert=couzin_predator_prey", "trainer=ppo"]


@pytest.fixture(scope="module")
def prey(tmp_path_factory):
    from ppgail.config import compose

    cfg = compose(["debug=tiny", "tracker=none", *PP], root=tmp_path_factory.mktemp("bcatt"))
    tr = job.build(cfg, torch.device("cpu"))
    return tr.ds, tr.policies["prey"]


def grads(pol, ds, attack, chunk_rows=10**6):
    t = ds.roles["prey"]
    n = 8
    pol = copy.deepcopy(pol)
    fit_bc(pol, t.x, t.mask, t.agent_mask, torch.arange(n), torch.arange(n, n + 4), lr=0.0,
           batch_size=n, max_epochs=1, progress=False, chunk_rows=chunk_rows, attack=attack)
    return [p.grad.clone() for p in pol.parameters()]


def test_the_minibatch_gradient_is_that_of_the_stratified_mean(prey):
    ds, pol0 = prey
    att = AttackFrames(0.7, 8.0, float(ds.scaling["dist_scale"]), "prey")
    t = ds.roles["prey"]
    idx = torch.arange(8)
    x, m, am = t.x[idx], t.mask[idx], t.agent_mask[idx]
    frames = att.frames(x, m)
    target, valid = target_actions(x, m, am)
    assert 0 < int((frames & valid).sum()) < int(valid.sum())
    ref = copy.deepcopy(pol0)
    loss = stratified_masked_mean((ref(x[..., :-1], m, deterministic=True) - target) ** 2, valid, frames, 0.7)
    loss.backward()
    for chunk_rows in (10**6, 2000):  # one chunk, and a window or so per chunk
        for g, p in zip(grads(pol0, ds, att, chunk_rows), ref.parameters(), strict=True):
            torch.testing.assert_close(g, p.grad, rtol=1e-4, atol=1e-7)
    plain = grads(pol0, ds, None)
    assert any(not torch.allclose(a, p.grad) for a, p in zip(plain, ref.parameters(), strict=True))


def test_early_stopping_follows_the_stratified_validation_mse(prey):
    ds, pol0 = prey
    t = ds.roles["prey"]
    att = AttackFrames(0.9, 8.0, float(ds.scaling["dist_scale"]), "prey")
    pol = copy.deepcopy(pol0)
    res = fit_bc(pol, t.x, t.mask, t.agent_mask, torch.arange(8), torch.arange(8, 12), lr=1e-3,
                 batch_size=4, max_epochs=3, patience=3, progress=False, attack=att)
    for row in res.history:
        assert {"val_mse", "val_attack_mse", "val_rest_mse"} <= set(row)
    best = min(0.9 * r["val_attack_mse"] + 0.1 * r["val_rest_mse"] for r in res.history)
    assert res.best_val_mse == pytest.approx(best)


def test_the_fingerprint_holds_the_lever_only_when_it_is_on(make_cfg):
    off = expected(make_cfg(*PP, "bc.attack_share=null"), "bc")
    assert not any(k.startswith("bc.attack") for k in off.items)
    assert expected(make_cfg(*PP, "bc.attack_share=null", "bc.attack_radius=3.0"),
                    "bc").digest == off.digest  # unused when off
    on = expected(make_cfg(*PP), "bc")  # the predator-prey default: {prey: 0.5}
    assert on.digest != off.digest and "bc.attack_share.prey" in on.items
    assert expected(make_cfg(*PP, "bc.attack_share={prey:0.5}", "bc.attack_radius=3.0"), "bc").digest != on.digest


def test_bad_settings_name_the_field(make_cfg, prey):
    ds, _ = prey
    cfg = make_cfg(*PP, "bc.attack_share=null")
    assert attack_frames(cfg.bc, "prey", ds) is None
    cfg.bc.attack_share = {"prey": 0.5}
    assert attack_frames(cfg.bc, "predator", ds) is None and attack_frames(cfg.bc, "prey", ds).share == 0.5
    cfg.bc.attack_share = 1.5
    with pytest.raises(ValueError, match=r"bc.attack_share = 1.5 for prey: expected a number in \[0, 1\]"):
        attack_frames(cfg.bc, "prey", ds)
    cfg.bc.attack_share, cfg.bc.attack_radius = 0.5, 0.0
    with pytest.raises(ValueError, match="bc.attack_radius = 0.0: expected a number > 0"):
        attack_frames(cfg.bc, "prey", ds)
    only_prey = job.build(make_cfg("expert=couzin_prey"), torch.device("cpu")).ds
    cfg.bc.attack_radius = 8.0
    with pytest.raises(ValueError, match="bc.attack_share needs a predator-prey expert with one predator"):
        attack_frames(cfg.bc, "prey", only_prey)


def test_the_bc_stage_reports_the_strata(make_cfg):
    from ppgail.stages import bc as bc_stage

    res = bc_stage.run(make_cfg(*PP, "bc.max_epochs={predator:2,prey:2}", "bc.attack_share={prey:0.75}"))
    s = res.summary["prey"]
    assert s["best_stratified_val_mse"] == pytest.approx(
        0.75 * s["best_val_attack_mse"] + 0.25 * s["best_val_rest_mse"])
    assert s["best_val_mse"] != pytest.approx(s["best_stratified_val_mse"])  # the plain one
    assert "best_val_attack_mse" not in res.summary["predator"]
    import pandas as pd  # the strata's curves are in the history the figure draws

    hist = pd.read_csv(res.curves["history"])
    assert hist.loc[hist.role == "prey", ["val_attack_mse", "val_rest_mse"]].notna().all().all()
    assert hist.loc[hist.role == "predator", "val_attack_mse"].isna().all()


def test_the_predator_prey_default_stratifies_bc_and_the_thesis_does_not():
    from ppgail.config import compose

    c = compose(["expert=couzin_predator_prey"])
    assert dict(c.bc.attack_share) == {"prey": 0.5}
    assert dict(c.trainer.stratify.bc_share) == {"prey": 0.5}          # the kept BC term follows
    c = compose(["expert=couzin_predator_prey", "bc.attack_share=null"])
    assert c.trainer.stratify.bc_share is None
    for ov in (["experiment=thesis_couzin_predator_prey"], ["expert=couzin_prey"]):
        c = compose(ov)
        assert c.bc.attack_share is None and c.trainer.stratify.bc_share is None
