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


def _warm(prey, warmup, wait_for, patience=50, epochs=5, lr=1e-3):
    ds, pol0 = prey
    t = ds.roles["prey"]
    att = AttackFrames(0.5, 8.0, float(ds.scaling["dist_scale"]), "prey", warmup, 0.9)
    pol = copy.deepcopy(pol0)
    res = fit_bc(pol, t.x, t.mask, t.agent_mask, torch.arange(8), torch.arange(8, 12), lr=lr,
                 batch_size=4, max_epochs=epochs, patience=patience, progress=False, attack=att,
                 wait_for=wait_for, generator=torch.Generator().manual_seed(0))
    return res


def test_the_attack_warmup_trains_at_its_share_until_the_turn_check_passes(prey):
    """bc.attack_warmup: share 0.9 from the first epoch through the first passing one (epoch
    2 here), then bc.attack_share; at most bc.attack_warmup epochs when none passes."""
    res = _warm(prey, 4, lambda row: row["epoch"] >= 2)
    assert [r["train_attack_share"] for r in res.history] == [0.9, 0.9, 0.9, 0.5, 0.5]
    assert (res.warmup, res.warmup_passed) == (3, True)
    res = _warm(prey, 2, lambda row: False)
    assert [r["train_attack_share"] for r in res.history] == [0.9, 0.9, 0.5, 0.5, 0.5]
    assert (res.warmup, res.warmup_passed) == (2, False)
    # the criterion stays the bc.attack_share mix, warmup epochs included
    best = min(0.5 * r["val_attack_mse"] + 0.5 * r["val_rest_mse"] for r in res.history)
    assert res.best_val_mse == pytest.approx(best)
    plain = _warm(prey, 0, None)
    assert (plain.warmup, plain.warmup_passed) == (0, None)
    assert "train_attack_share" not in plain.history[0]


def test_the_warmup_share_is_the_one_the_gradient_follows(prey):
    """Its first epoch is the 0.9-share fit's first epoch, not the 0.5 one's: lower attack MSE."""
    ds, pol0 = prey
    t = ds.roles["prey"]
    dist = float(ds.scaling["dist_scale"])
    runs = {}
    for name, att in {"warm": AttackFrames(0.5, 8.0, dist, "prey", 3, 0.9),
                      "at 0.9": AttackFrames(0.9, 8.0, dist, "prey"),
                      "at 0.5": AttackFrames(0.5, 8.0, dist, "prey")}.items():
        pol = copy.deepcopy(pol0)
        fit_bc(pol, t.x, t.mask, t.agent_mask, torch.arange(8), torch.arange(8, 12), lr=1e-2,
               batch_size=4, max_epochs=1, progress=False, attack=att, wait_for=lambda row: False,
               generator=torch.Generator().manual_seed(0))
        runs[name] = pol
    for a, b in zip(runs["warm"].parameters(), runs["at 0.9"].parameters(), strict=True):
        torch.testing.assert_close(a, b)
    assert any(not torch.allclose(a, b) for a, b in zip(runs["warm"].parameters(),
                                                        runs["at 0.5"].parameters(), strict=True))


def test_patience_does_not_count_during_the_warmup(prey):
    res = _warm(prey, 3, lambda row: False, patience=1, epochs=8, lr=0.0)  # no epoch improves
    assert res.epochs == 4 and res.warmup == 3  # three warmup epochs, then patience 1


def test_bad_warmup_settings_name_the_field(make_cfg, prey, caplog):
    ds, _ = prey
    cfg = make_cfg(*PP, "bc.attack_warmup={prey:5}")
    att = attack_frames(cfg.bc, "prey", ds)
    assert (att.warmup_epochs, att.warmup_share, att.share) == (5, 0.9, 0.5)
    assert attack_frames(cfg.bc, "predator", ds) is None
    cfg.bc.attack_warmup_share = 0.3
    with pytest.raises(ValueError, match=r"bc.attack_warmup_share = 0.3 for prey: expected a number in "
                                         r"\[bc.attack_share, 1\] = \[0.5, 1\]"):
        attack_frames(cfg.bc, "prey", ds)
    cfg.bc.attack_warmup_share, cfg.bc.attack_warmup = 0.9, -2
    with pytest.raises(ValueError, match="bc.attack_warmup = -2 for prey: expected an integer >= 0"):
        attack_frames(cfg.bc, "prey", ds)
    cfg.bc.attack_warmup, cfg.bc.attack_share = 5, None
    with caplog.at_level("WARNING", logger="ppgail.train.bc"):
        assert attack_frames(cfg.bc, "prey", ds) is None
    assert "bc.attack_warmup=5 is ignored, as bc.attack_share is null" in caplog.text
    t = ds.roles["prey"]
    with pytest.raises(ValueError, match="bc.attack_warmup needs the turn check"):
        fit_bc(copy.deepcopy(prey[1]), t.x, t.mask, t.agent_mask, torch.arange(8), None,
               max_epochs=1, progress=False, attack=AttackFrames(0.5, 8.0, 1.0, "prey", 2))


def test_the_fingerprint_holds_the_warmup_only_when_it_is_on(make_cfg):
    off = expected(make_cfg(*PP, "bc.turn_wait=0", "bc.attack_warmup=null"), "bc")
    assert not any(k.startswith("bc.attack_warmup") for k in off.items)
    assert "evaluate.flee_windows" not in off.items
    assert expected(make_cfg(*PP, "bc.turn_wait=0", "bc.attack_warmup=null", "bc.attack_warmup_share=0.8"),
                    "bc").digest == off.digest  # unused when off
    on = expected(make_cfg(*PP, "bc.turn_wait=0"), "bc")  # the predator-prey default: {prey: 20}
    assert on.digest != off.digest and on.items["bc.attack_warmup.prey"] == 20
    assert "evaluate.flee_windows" in on.items  # the turn check ends the warmup: its settings count
    assert expected(make_cfg(*PP, "bc.turn_wait=0", "bc.attack_share=null"), "bc").digest == expected(
        make_cfg(*PP, "bc.turn_wait=0", "bc.attack_share=null", "bc.attack_warmup=null"), "bc").digest
