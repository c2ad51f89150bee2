"""BC pretraining (thesis §4.5) and the bc stage."""

import math

import pytest
import torch

from ppgail.data.features import action_from_turn
from ppgail.models.policy import ModularPolicy
from ppgail.train.bc import fit_bc, target_actions


def _nearest_neighbour_expert(b=48, t=3, a=4, n=5, seed=0):
    """Focal agents that always turn towards their nearest present neighbour."""
    g = torch.Generator().manual_seed(seed)
    pos = torch.rand(b, t, a, n, 2, generator=g) - 0.5
    vel = torch.rand(b, t, a, n, 2, generator=g) - 0.5
    mask = torch.rand(b, t, a, n, generator=g) > 0.2
    mask[..., 0] = True
    dist = pos.norm(dim=-1).masked_fill(~mask, math.inf)
    near = dist.argmin(-1)[..., None, None].expand(b, t, a, 1, 2)
    p = pos.gather(-2, near)[..., 0, :]
    action = action_from_turn(torch.atan2(p[..., 1], p[..., 0]), math.pi / 2)
    x = torch.cat([pos, vel, action[..., None, None].expand(b, t, a, n, 1)], -1)
    x = x * mask[..., None]  # the dataset zeroes masked rows, the action included
    return x, mask, torch.ones(b, t, a, dtype=torch.bool)


def test_bc_learns_to_turn_towards_the_nearest_neighbour():
    x, mask, agent_mask = _nearest_neighbour_expert()
    torch.manual_seed(0)
    pol = ModularPolicy(4, (32, 16, 8))
    logged = []

    class Tracker:
        def log_metrics(self, m, step=None):
            logged.append(m)

    res = fit_bc(pol, x, mask, agent_mask, torch.arange(36), torch.arange(36, 48), lr=1e-2,
                 batch_size=8, max_epochs=150, patience=20, role="prey", tracker=Tracker(),
                 generator=torch.Generator().manual_seed(0), progress=False)
    print(f"BC nearest-neighbour expert: val MSE {res.best_val_mse:.4f} vs constant-action "
          f"baseline {res.baseline_mse:.4f} ({res.epochs} epochs)")
    assert res.best_val_mse < 0.25 * res.baseline_mse
    # best weights restored: the returned policy has the best validation MSE
    tgt, ok = target_actions(x[36:], mask[36:], agent_mask[36:])
    with torch.no_grad():
        pred = pol(x[36:, ..., :-1], mask[36:], deterministic=True)
    assert ((pred - tgt)[ok] ** 2).mean().item() == pytest.approx(res.best_val_mse, rel=1e-4)
    assert {"bc/prey/train_mse", "bc/prey/val_mse"} <= set(logged[0])
    assert "bc/prey/baseline_mse" in logged[-1]


def test_absent_focal_agents_are_excluded_and_early_stopping_stops():
    x, mask, agent_mask = _nearest_neighbour_expert(b=16)
    agent_mask[:, :, 0] = False
    x_bad = x.clone()
    x_bad[:, :, 0, :, -1] = 100.0  # garbage targets of absent focal agents
    runs = []
    for xx in (x, x_bad):
        torch.manual_seed(0)
        pol = ModularPolicy(4, (8, 4, 4))
        runs.append(fit_bc(pol, xx, mask, agent_mask, torch.arange(12), torch.arange(12, 16),
                           lr=0.0, max_epochs=50, patience=3, progress=False))
    a, b = runs
    assert a.baseline_mse == b.baseline_mse and a.train_mean_action == b.train_mean_action
    assert a.best_val_mse == pytest.approx(b.best_val_mse)
    assert a.epochs == 4  # lr 0: no improvement after epoch 0, patience 3
    assert a.converged and b.converged  # early stopping fired
    with pytest.raises(ValueError, match=r"state channels \+ action"):
        fit_bc(ModularPolicy(5, (8, 4, 4)), x, mask, agent_mask, torch.arange(4), None)


def test_bc_stopped_by_the_epoch_cap_is_flagged_and_warned(caplog):
    x, mask, agent_mask = _nearest_neighbour_expert(b=16)
    torch.manual_seed(0)
    with caplog.at_level("WARNING", logger="ppgail.train.bc"):
        res = fit_bc(ModularPolicy(4, (8, 4, 4)), x, mask, agent_mask, torch.arange(12),
                     torch.arange(12, 16), lr=1e-2, batch_size=4, max_epochs=3, patience=10,
                     role="prey", progress=False)
    assert res.epochs == 3 and not res.converged
    assert "BC prey stopped at bc.max_epochs=3 before early stopping" in caplog.text
    assert f"best epoch {res.best_epoch + 1} of 3" in caplog.text


def test_bc_stage_on_the_expert_dataset(make_cfg):
    from ppgail.data.tensors import load_dataset
    from ppgail.models.checkpoint import CheckpointError, feature_layout, load_checkpoint
    from ppgail.stages import bc as bc_stage
    from ppgail.train.bc import load_bc

    cfg = make_cfg("expert=couzin_predator_prey", "bc.max_epochs={predator:3,prey:2}")
    res = bc_stage.run(cfg)
    assert res.path.exists() and set(res.summary) == {"predator", "prey"}
    # bc.max_epochs per role (the predator's epochs are ~30x cheaper than the prey's)
    assert res.summary["predator"]["epochs"] == 3 and res.summary["prey"]["epochs"] == 2
    for s in res.summary.values():
        assert math.isfinite(s["best_val_mse"]) and s["baseline_mse"] > 0
        assert s["converged"] is False  # 2-3 epochs, patience 10: stopped by the cap
    # the learning curves, named after the BC file, beside it
    import pandas as pd

    assert res.curves["figure"].name == res.path.stem + "_curves.png"
    assert res.curves["figure"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    hist = pd.read_csv(res.curves["history"])
    assert hist.groupby("role")["epoch"].max().to_dict() == {"predator": 3, "prey": 2}
    assert hist["val_mse"].notna().all()
    ds = load_dataset(cfg.paths.tensors, "cpu")
    pols = load_bc(res.path, ds=ds)
    assert pols["prey"].in_features == 5 and pols["predator"].in_features == 4
    t = ds.roles["prey"]
    with torch.no_grad():
        ref = res.policies["prey"](t.x[:2, ..., :-1], t.mask[:2], deterministic=True)
        assert torch.equal(pols["prey"](t.x[:2, ..., :-1], t.mask[:2], deterministic=True), ref)
    ckpt = load_checkpoint(res.path, {"layout": feature_layout(ds)})
    assert ckpt["config"]["expert"]["name"] == "couzin_predator_prey"
    # a prey-only layout is refused with the differing field named
    wrong = {"layout": {"prey": {"role": "prey", "channels": ["dx", "dy", "vx", "vy"]}}}
    with pytest.raises(CheckpointError, match=r"meta\.layout\.prey\.channels"):
        load_checkpoint(res.path, wrong)


def test_chunked_minibatches_give_the_same_gradient():
    x, mask, agent_mask = _nearest_neighbour_expert(b=16)
    runs = []
    for chunk_rows in (10**6, 60):  # one chunk per minibatch vs one window per chunk
        torch.manual_seed(0)
        pol = ModularPolicy(4, (8, 4, 4))
        res = fit_bc(pol, x, mask, agent_mask, torch.arange(12), torch.arange(12, 16), lr=0.0,
                     batch_size=12, max_epochs=1, progress=False, chunk_rows=chunk_rows)
        runs.append((pol, res))
    (a, ra), (b, rb) = runs
    assert ra.history[0]["train_mse"] == pytest.approx(rb.history[0]["train_mse"], rel=1e-6)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):  # the minibatch gradient
        assert pa.grad is not None
        torch.testing.assert_close(pa.grad, pb.grad, rtol=1e-5, atol=1e-8)



def test_role_epochs():
    from ppgail.train.bc import role_epochs

    assert role_epochs(7, "prey") == 7
    assert role_epochs({"predator": 9, "prey": 2}, "prey") == 2
    assert role_epochs({"predator": 9}, "prey") == 500


def _fit(wait=0, wait_for=None, max_epochs=3):
    x, mask, agent_mask = _nearest_neighbour_expert()
    torch.manual_seed(0)
    pol = ModularPolicy(4, (32, 16, 8))
    res = fit_bc(pol, x, mask, agent_mask, torch.arange(36), torch.arange(36, 48), lr=1e-2,
                 batch_size=8, max_epochs=max_epochs, patience=50, role="prey",
                 generator=torch.Generator().manual_seed(0), progress=False,
                 wait=wait, wait_for=wait_for)
    tgt, ok = target_actions(x[36:], mask[36:], agent_mask[36:])
    with torch.no_grad():
        mse = ((pol(x[36:, ..., :-1], mask[36:], deterministic=True) - tgt)[ok] ** 2).mean().item()
    return pol, res, mse


def test_the_turn_wait_trains_on_until_an_epoch_passes_and_keeps_that_epoch():
    """bc.turn_wait (fit_bc's wait / wait_for): stopped at max_epochs=3 with the test failing,
    BC trains on and stops at the first passing epoch (here epoch 5), keeping its weights."""
    _, res, mse = _fit(wait=10, wait_for=lambda row: row["epoch"] >= 5)
    assert (res.waited, res.wait_passed, res.epochs, res.best_epoch) == (3, True, 6, 5)
    assert [r["epoch"] for r in res.history] == list(range(6))
    assert mse == pytest.approx(res.history[5]["val_mse"], rel=1e-4)  # epoch 5's weights


def test_a_passing_turn_check_leaves_bc_bit_for_bit_and_a_failing_one_keeps_the_best_epoch():
    plain, res0, _ = _fit()
    same, res1, _ = _fit(wait=10, wait_for=lambda row: True)
    assert (res1.waited, res1.wait_passed, res0.wait_passed) == (0, True, None)
    assert all(torch.equal(a, b) for a, b in zip(plain.state_dict().values(), same.state_dict().values(), strict=True))
    assert res1.history == res0.history
    _, res, mse = _fit(wait=4, wait_for=lambda row: False)
    assert (res.waited, res.wait_passed, res.epochs) == (4, False, 7)
    assert res.best_epoch == min(range(7), key=lambda e: res.history[e]["val_mse"]) >= 3
    assert mse == pytest.approx(res.best_val_mse, rel=1e-4)  # the best epoch's weights, wait included
    with pytest.raises(ValueError, match="bc.turn_wait must be an integer >= 0"):
        _fit(wait=-1)
