"""The flee section: which way a policy turns near the predator / the nearest prey."""

import pytest
import torch

from ppgail.analysis.flee import turn_rates
from ppgail.stages import gail as job


class Rule(torch.nn.Module):
    """Turns away from (``sign=-1``) or toward (``+1``) row 0's lateral offset (prey: the
    predator; channels 1-2), or toward the nearest row (predator; channels 0-1)."""

    def __init__(self, role, sign):
        super().__init__()
        self.role, self.sign = role, sign

    def forward(self, x, m, deterministic=True):
        if self.role == "prey":
            dy = x[..., 0, 2]
        else:
            rng = torch.hypot(x[..., 0], x[..., 1]).masked_fill(~m, float("inf"))
            dy = x[..., 1].gather(-1, rng.argmin(-1, keepdim=True))[..., 0]
        return 0.5 + 0.5 * self.sign * torch.sign(dy)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    from ppgail.config import compose

    cfg = compose(["debug=tiny", "tracker=none", "expert=couzin_predator_prey"],
                  root=tmp_path_factory.mktemp("flee"))
    return job.build(cfg, torch.device("cpu")).ds


def test_rule_policies_score_one_and_zero_and_the_expert_flees(ds):
    pols = {"away": {"prey": Rule("prey", -1), "predator": Rule("predator", 1)},
            "toward": {"prey": Rule("prey", 1), "predator": Rule("predator", -1)}}
    tab = turn_rates(pols, ds, ds.split["val"], radii=(3.0, 8.0)).set_index(["source", "role", "radius"])
    for role in ("prey", "predator"):
        for r in (3.0, 8.0):
            assert tab.loc[("away", role, r), "frames"] > 0
            assert tab.loc[("away", role, r), "share"] == pytest.approx(1.0, abs=0.02)  # dy == 0 is rare
            assert tab.loc[("toward", role, r), "share"] == pytest.approx(0.0)
    # the Couzin prey turn straight away inside their threat radius 8
    assert tab.loc[("expert", "prey", 8.0), "share"] > 0.7
    # a larger radius holds more frames
    assert tab.loc[("expert", "prey", 8.0), "frames"] > tab.loc[("expert", "prey", 3.0), "frames"]


def test_a_prey_only_expert_is_refused(make_cfg):
    only = job.build(make_cfg("expert=couzin_prey"), torch.device("cpu")).ds
    with pytest.raises(ValueError, match="flee section needs a predator-prey expert"):
        turn_rates({}, only, only.split["val"], (3.0,))


def test_the_figure_has_a_panel_per_role_and_radius_with_the_shares(ds):
    from ppgail.analysis.flee import plot_rates

    pols = {"bc": {"prey": Rule("prey", -1), "predator": Rule("predator", 1)}}
    tab = turn_rates(pols, ds, ds.split["val"], radii=(3.0, 8.0))
    fig = plot_rates(tab)
    assert len(fig.axes) == 4
    for ax in fig.axes:
        heights = sorted(round(p.get_height(), 6) for p in ax.patches)
        assert len(heights) == 2 and heights[-1] == pytest.approx(1.0, abs=0.02)  # the rule policy


class Still(torch.nn.Module):
    """Never turns (action 0.5): counts as not turning the expert's way on every frame."""

    def forward(self, x, m, deterministic=True):
        return torch.full(x.shape[:3], 0.5)


def test_flee_check_passes_a_fleeing_bc_and_flags_one_at_chance(ds):
    from ppgail.analysis.flee import flee_check, flee_warnings

    good = flee_check({"prey": Rule("prey", -1), "predator": Rule("predator", 1)}, ds, radius=8.0)
    assert {r: c["learned"] for r, c in good.items()} == {"prey": True, "predator": True}
    assert good["prey"]["share"] == pytest.approx(1.0, abs=0.02) and good["prey"]["expert"] > 0.7
    assert flee_warnings(good) == []
    bad = flee_check({"prey": Still(), "predator": Rule("predator", 1)}, ds, radius=8.0)
    assert bad["prey"]["share"] == 0.0 and not bad["prey"]["learned"] and bad["predator"]["learned"]
    assert bad["prey"]["expert"] == good["prey"]["expert"]  # the same seeded windows
    (line,) = flee_warnings(bad)
    assert line.startswith("BC prey turn away from the predator on 0% of the ")
    assert f"the expert on {bad['prey']['expert']:.0%}" in line and "within 8 units" in line


def test_bc_training_stores_its_turn_check_and_the_check_warns_for_a_role_at_chance(make_cfg, caplog):
    import logging

    from ppgail.stages.inputs import bc_policies, expert_dataset
    from ppgail.train.bc import load_bc, turn_check

    cfg = make_cfg("expert=couzin_predator_prey", "bc.max_epochs=1")
    data = expert_dataset(cfg, "cpu")
    pols = bc_policies(cfg, data)
    saved = torch.load(cfg.paths.bc, weights_only=False)
    turns = saved["state"]["bc"]["prey"]["turn_share"]
    assert set(turns) == {"share", "expert", "frames", "radius", "learned"} and turns["frames"] > 0
    assert turns == turn_check(cfg, load_bc(cfg.paths.bc, data), data)["prey"]  # loaded = trained
    still = {"prey": Still(), "predator": pols["predator"]}
    with caplog.at_level(logging.WARNING, logger="ppgail.train.bc"):
        turn_check(cfg, still, data)
    assert any("BC prey turn away from the predator on 0%" in r.getMessage() for r in caplog.records)


def test_bc_history_holds_the_turn_share_per_epoch_and_the_figure_draws_it(make_cfg):
    from ppgail.analysis.bc_curves import figure, history_table
    from ppgail.stages.inputs import expert_dataset
    from ppgail.train.bc import train_bc

    cfg = make_cfg("expert=couzin_predator_prey", "bc.max_epochs=2", "bc.patience=5")
    data = expert_dataset(cfg, "cpu")
    pols = train_bc(cfg, data, progress=False)
    for role, res in pols.results.items():
        shares = [row["val_turn_share"] for row in res.history]
        assert len(shares) == 2 and all(0.0 <= v <= 1.0 for v in shares), role
        expert = {row["expert_turn_share"] for row in res.history}
        assert expert == {pols.turns[role]["expert"]}, role  # the same windows as the final check
    # the best epoch's share is the final check's: the BC keeps the best epoch's weights
    prey = pols.results["prey"]
    assert prey.best_row["val_turn_share"] == pytest.approx(pols.turns["prey"]["share"])
    df = history_table(pols.results)
    assert {"val_turn_share", "expert_turn_share"} <= set(df.columns)
    fig = figure(pols.results)
    assert len(fig.axes) == 4  # a loss axis and a turn-share twin per role
    twin = fig.axes[2]
    assert twin.get_ylim() == (0.0, 1.0)


def test_a_prey_only_expert_has_no_turn_share(make_cfg):
    from ppgail.stages.inputs import expert_dataset
    from ppgail.train.bc import train_bc

    cfg = make_cfg("expert=couzin_prey", "bc.max_epochs=1")
    pols = train_bc(cfg, expert_dataset(cfg, "cpu"), progress=False)
    assert pols.turns == {} and "val_turn_share" not in pols.results["prey"].history[0]


def test_bc_turn_wait_trains_the_named_role_on_and_is_fingerprinted(make_cfg, monkeypatch):
    """bc.turn_wait={prey: 3} through train_bc: with a turn test that passes from epoch 2 on, the
    prey (stopped at bc.max_epochs=1) train epochs 1 and 2 more and keep epoch 2; the predator,
    not named, stops as before. The saved summary says so, and the fingerprint carries the wait
    and the check's settings (without a wait, neither)."""
    import ppgail.analysis.flee as flee
    from ppgail.data.fingerprint import expected
    from ppgail.stages.inputs import expert_dataset
    from ppgail.train.bc import train_bc

    monkeypatch.setattr(flee, "row_learned", lambda row: row["epoch"] >= 2)
    cfg = make_cfg("expert=couzin_predator_prey", "bc.max_epochs=1", "bc.turn_wait={prey: 3}")
    data = expert_dataset(cfg, "cpu")
    pols = train_bc(cfg, data, progress=False)
    prey, pred = pols.results["prey"], pols.results["predator"]
    assert (prey.waited, prey.wait_passed, prey.epochs, prey.best_epoch) == (2, True, 3, 2)
    assert (pred.waited, pred.wait_passed, pred.epochs) == (0, None, 1)
    saved = torch.load(cfg.paths.bc, weights_only=False)["state"]["bc"]
    assert (saved["prey"]["waited"], saved["prey"]["wait_passed"]) == (2, True)
    # the default's bc.attack_warmup={prey: 20}: its one epoch (the cap) at 0.9, the wait's at 0.5
    assert [r["train_attack_share"] for r in prey.history] == [0.9, 0.5, 0.5]
    assert (saved["prey"]["warmup"], saved["prey"]["warmup_passed"]) == (1, False)
    assert (pred.warmup, pred.warmup_passed) == (0, None)
    assert saved["prey"]["turn_share"]["share"] == pytest.approx(prey.history[2]["val_turn_share"])

    on = expected(cfg, "bc").items  # off: no wait, and no bc.attack_warmup (which also reads the check)
    off = expected(make_cfg("expert=couzin_predator_prey", "bc.attack_warmup=null"), "bc").items
    assert on["bc.turn_wait.prey"] == 3 and "train.long_eval.turn_radius" in on
    assert not any(k.startswith("bc.turn_wait") or k.startswith("train.") for k in off)
    moved = make_cfg("expert=couzin_predator_prey", "bc.max_epochs=1", "bc.turn_wait={prey: 3}",
                     "train.long_eval.turn_radius=3.0")
    assert expected(moved, "bc").digest != expected(cfg, "bc").digest


def test_bad_turn_waits_are_refused_naming_the_field(make_cfg):
    from ppgail.config import ConfigError, validate_config
    from ppgail.stages.inputs import expert_dataset
    from ppgail.train.bc import train_bc

    for bad in ("bc.turn_wait=-1", "bc.turn_wait={prey: 2.5}", "bc.turn_wait=lots"):
        with pytest.raises(ConfigError, match="bc.turn_wait"):
            validate_config(make_cfg("expert=couzin_predator_prey", bad))
    cfg = make_cfg("expert=couzin_prey", "bc.max_epochs=1", "bc.turn_wait=2")
    with pytest.raises(ValueError, match="bc.turn_wait needs the BC turn check"):
        train_bc(cfg, expert_dataset(cfg, "cpu"), progress=False)
