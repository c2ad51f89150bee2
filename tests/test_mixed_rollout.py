"""ppgail.sim.mixed: one role on the Couzin rule, the other on its policy (evaluate.expert_swap)."""

import pytest
import torch

from ppgail.data.features import turn_from_action
from ppgail.models.policy import ModularPolicy
from ppgail.sim.arena import Arena, ArenaState
from ppgail.sim.couzin import CouzinModel, PredatorParams
from ppgail.sim.mixed import mixed_rollout

HIDDEN = (8, 4, 4)


def arena(n_prey=6, **kw):
    args = dict(prey_speed=5.0, pred_speed=5.0, step_size=0.5, max_turn=0.25, max_speed=5.0,
                boundary="reflect")
    args.update(kw)
    return Arena(50.0, 50.0, n_prey, 1, **args)


def model(n_prey=6, noise=0.0, **kw):
    return CouzinModel(n_prey, 1, predator=PredatorParams(turn_rate=0.25, noise_std=noise,
                                                          chase_radius=40.0),
                       noise_std=noise, turn_rate=0.25, width=50, height=50, **kw)


def policies():
    torch.manual_seed(3)
    return {"predator": ModularPolicy(4, HIDDEN), "prey": ModularPolicy(5, HIDDEN)}


def start(e=3, n_prey=6):
    g = torch.Generator().manual_seed(1)
    return model(n_prey).initial_state((e,), 15.0, g)


def at(ro, t) -> ArenaState:
    return ArenaState(ro.pos[:, t], ro.heading[:, t], ro.present[:, t])


@pytest.mark.parametrize("rule", ["predator", "prey"])
def test_rule_role_turns_by_couzin_and_policy_role_by_its_action(rule):
    ar, cz, init = arena(), model(), start()
    ro = mixed_rollout(ar, cz, policies(), init, 12, (rule,), torch.Generator().manual_seed(0))
    assert ro.pos.shape == (3, 13, 7, 2) and ro.turn.shape == ro.action.shape == (3, 12, 7)
    rule_agents = slice(0, 1) if rule == "predator" else slice(1, 7)
    pol_agents = slice(1, 7) if rule == "predator" else slice(0, 1)
    for t in range(12):
        s = at(ro, t)
        # noise-free Couzin model: the rule's turn is a known function of the recorded state
        want = cz.turn_towards(s, cz.desired_direction(s))
        torch.testing.assert_close(ro.turn[:, t, rule_agents], want[:, rule_agents])
        torch.testing.assert_close(ro.turn[:, t, pol_agents],
                                   turn_from_action(ro.action[:, t, pol_agents], ar.max_turn))
    assert torch.isnan(ro.action[:, :, rule_agents]).all()
    assert torch.isfinite(ro.action[:, :, pol_agents]).all()
    # the kinematics are the arena's: speed x step per step (walls reflect, they do not stop)
    step = (ro.pos[:, 1:] - ro.pos[:, :-1]).norm(dim=-1)
    inner = ((ro.pos[:, 1:] > 1) & (ro.pos[:, 1:] < 49)).all(-1)
    torch.testing.assert_close(step[inner], torch.full_like(step[inner], 2.5))


def test_couzin_predator_chases_and_random_predator_does_not():
    """The point of the swap: the rule predator pursues the same prey the policy one ignores."""
    from ppgail.metrics.intergroup import pursuit_alignment

    ar, cz, init = arena(), model(), start(e=8)
    pols = policies()
    rule = mixed_rollout(ar, cz, pols, init, 30, ("predator",), torch.Generator().manual_seed(0))
    own = mixed_rollout(ar, cz, pols, init, 30, ("prey",), torch.Generator().manual_seed(0))
    pa_rule = pursuit_alignment(rule.pos[:, 1:], rule.heading[:, 1:]).nanmean()
    pa_pol = pursuit_alignment(own.pos[:, 1:], own.heading[:, 1:]).nanmean()
    assert pa_rule > 0.4 > 0.1 > pa_pol  # measured: 0.46 and 0.06


def test_bad_roles_and_kinematics_are_named():
    ar, cz, init, pols = arena(), model(), start(), policies()
    with pytest.raises(ValueError, match="some but not all"):
        mixed_rollout(ar, cz, pols, init, 2, ("predator", "prey"))
    with pytest.raises(ValueError, match="unknown: \\['shark'\\]"):
        mixed_rollout(ar, cz, pols, init, 2, ("shark",))
    with pytest.raises(ValueError, match="missing: \\['prey'\\]"):
        mixed_rollout(ar, cz, {"predator": pols["predator"]}, init, 2, ("predator",))
    with pytest.raises(ValueError, match="differ in \\['speed'\\]"):
        mixed_rollout(arena(prey_speed=4.0), cz, pols, init, 2, ("predator",))
    with pytest.raises(ValueError, match="boundary"):
        mixed_rollout(arena(boundary="periodic"), cz, pols, init, 2, ("predator",))


def test_expert_swaps_say_why_they_are_skipped():
    from types import SimpleNamespace

    from omegaconf import OmegaConf

    from ppgail.analysis.long_horizon import expert_swaps

    def ctx(source, npred, sources):
        cfg = OmegaConf.create({"expert": {"source": source, "couzin": {"r_repulsion": 1.0}}})
        return SimpleNamespace(cfg=cfg, ds=SimpleNamespace(n_predators=npred), sources=sources)

    assert expert_swaps(ctx("video", 1, {"gail_last": {}}), None, 5) == (
        {}, "evaluate.expert_swap needs a Couzin expert (the rule stands in for a role)")
    assert expert_swaps(ctx("couzin", 0, {"gail_last": {}}), None, 5)[1].startswith(
        "evaluate.expert_swap needs a predator and gail_last (last.pt)")
    assert expert_swaps(ctx("couzin", 1, {}), None, 5)[0] == {}
