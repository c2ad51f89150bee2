import copy

import pytest
import torch
from trainer_helpers import (
    flat_params,
    init_fn,
    mean_action,
    tiny_arena,
    tiny_policies,
    turn_left_reward,
)

from ppgail.train.gradcommon import NonFiniteError
from ppgail.train.ppo import PPOConfig, PPOTrainer, ValueNet

CFG = dict(worlds=24, horizon=12, epochs=8, minibatch=512, lr=1e-2, gamma=0.5, clip=1.0)


def make(lr=1e-2, noise="per_neighbour", reward=turn_left_reward, seed=0, **kw):
    arena = tiny_arena()
    pols = tiny_policies(noise=noise)
    cfg = {**CFG, "lr": lr, **kw}
    tr = PPOTrainer(arena, pols, reward, init_fn(arena), cfg, torch.Generator().manual_seed(seed))
    return arena, pols, tr


@pytest.mark.parametrize("noise", ["per_neighbour", "pooled"])
def test_ppo_learns_to_turn_left_and_not_without_update(noise):
    arena, pols, tr = make(noise=noise)
    before = mean_action(arena, pols)
    for _ in range(6):
        stats = tr.step()
    after = mean_action(arena, pols)
    assert after > before + 0.08, (before, after)
    assert stats["ppo/prey/reward"] > 0.1
    # the same run with the update disabled (lr = 0) does not move
    arena0, pols0, tr0 = make(lr=0.0, noise=noise)
    p0 = flat_params(pols0).clone()
    for _ in range(2):
        tr0.step()
    assert torch.equal(flat_params(pols0), p0)
    assert abs(mean_action(arena0, pols0) - before) < 1e-6


def test_ppo_batch_shapes_and_logprob_match_policy():
    arena, pols, tr = make()
    win, acts = tr.collect()
    a, logp, kept = acts["prey"]
    assert a.shape == (24, 12, 4) and logp.shape == (24, 12, 4) and kept.shape == (24, 12, 4)
    assert win["prey"].x.shape == (24, 13, 4, 4, 5)
    r, v = turn_left_reward(win)["prey"]
    td = tr._tensordict("prey", win["prey"], a, logp, r, v)
    assert td.batch_size == torch.Size([24 * 4, 12])
    assert bool(td["next", "done"][:, -1].all()) and not bool(td["next", "done"][:, :-1].any())
    loc, scale = pols["prey"].distribution(td["x"], td["mask"])
    lp = torch.distributions.Normal(loc, scale).log_prob(td["action"][..., 0])
    torch.testing.assert_close(lp, td["sample_log_prob"][..., 0])
    # the scale kept per transition is the one the action was sampled with
    torch.testing.assert_close(kept.transpose(1, 2).flatten(0, 1), scale)
    tr.gae["prey"](td)
    assert td["advantage"].shape == (96, 12, 1) and torch.isfinite(td["advantage"]).all()


def test_ppo_resume_is_bit_identical():
    arena, pols, tr = make()
    tr.step()
    state = copy.deepcopy(tr.state_dict())
    pols_b = copy.deepcopy(pols)
    tr_b = PPOTrainer(arena, pols_b, turn_left_reward, init_fn(arena), CFG,
                      torch.Generator().manual_seed(999))
    tr_b.load_state_dict(state)
    assert tr_b.iteration == 1
    sa, sb = tr.step(), tr_b.step()
    assert sa == sb and tr.iteration == tr_b.iteration == 2
    assert torch.equal(flat_params(pols), flat_params(pols_b))


def test_ppo_non_finite_reward_names_quantity():
    def bad(win):
        out = turn_left_reward(win)
        r, v = out["prey"]
        out["prey"] = (r * float("nan"), v)
        return out

    _, _, tr = make(reward=bad)
    with pytest.raises(NonFiniteError, match="prey reward at iteration 0"):
        tr.step()


def test_ppo_config_errors_and_reward_shape():
    with pytest.raises(ValueError, match="trainer.horizon"):
        PPOConfig.from_cfg({"horizon": 0})
    with pytest.raises(ValueError, match="trainer.gamma"):
        PPOConfig.from_cfg({"gamma": 1.5})

    def short(win):
        return {r: (v[0][:, :-1], v[1][:, :-1]) for r, v in turn_left_reward(win).items()}

    _, _, tr = make(reward=short)
    with pytest.raises(ValueError, match="reward_fn must give"):
        tr.step()
    with pytest.raises(ValueError, match="bc_weight"):
        make(bc_weight=0.5)


def test_value_net_ignores_masked_rows():
    net = ValueNet(5, (8, 8))
    x = torch.randn(3, 6, 5)
    mask = torch.ones(3, 6, dtype=torch.bool)
    mask[:, 4:] = False
    y = net(x, mask)
    x2 = x.clone()
    x2[:, 4:] = 1e3
    assert y.shape == (3, 1) and torch.equal(y, net(x2, mask))


def test_last_windows_cut_to_expert_length():
    from ppgail.train.gradcommon import cut_windows

    _, _, tr = make()
    tr.step()
    (win,) = tr.last_windows
    w = cut_windows(win["prey"], length=4, stride=2)
    assert w.x.shape == (24 * 5, 4, 4, 4, 5)  # 13 frames -> starts 0, 2, .., 8
    torch.testing.assert_close(w.x[1], win["prey"].x[0, 2:6])
    with pytest.raises(ValueError, match="windows.length=20"):
        cut_windows(win["prey"], 20)


def _trainer_cfg(make_cfg, name):
    try:  # the trainer group joins the defaults list when the GAIL core wires it
        return make_cfg(f"trainer={name}", "lever=none")  # the trainer settings alone, no lever
    except Exception:  # noqa: BLE001
        return make_cfg(f"+trainer={name}", "lever=none")


@pytest.mark.parametrize("name", ["es", "ppo", "bptt"])
def test_trainer_config_group_composes(make_cfg, name):
    from ppgail.train.bptt import BPTTConfig

    cfg = _trainer_cfg(make_cfg, name)
    assert cfg.trainer.name == name and cfg.trainer.stratify.attack_share is None
    assert cfg.policy.noise == "per_neighbour" and cfg.critic.input == "embedding"
    assert cfg.encoder.augment.protect_relations is False
    if name == "ppo":
        c = PPOConfig.from_cfg(cfg.trainer)
        assert (c.worlds, c.horizon, c.value_hidden) == (64, 32, (32, 32))
    if name == "bptt":
        assert BPTTConfig.from_cfg(cfg.trainer).bptt_steps == 10


@pytest.mark.parametrize("loss", ["mse", "nll"])
def test_ppo_bc_loss_pulls_towards_expert_actions(loss):
    from trainer_helpers import constant_expert

    from ppgail.train.bptt import expert_bc_fn

    arena = tiny_arena()
    ds = constant_expert(arena, 0.9)

    def zero(win):
        return {r: (w.x[:, 1:, :, 0, 0] * 0.0, w.agent_mask[:, 1:]) for r, w in win.items()}

    pols = tiny_policies()
    tr = PPOTrainer(arena, pols, zero, init_fn(arena),
                    {**CFG, "worlds": 4, "horizon": 4, "epochs": 4, "minibatch": 32, "bc_weight": 1.0,
                     "lr": 3e-2},
                    torch.Generator().manual_seed(0), bc_fn=expert_bc_fn(ds, 16, loss=loss))
    first = tr.step()["ppo/prey/bc"]
    for _ in range(8):
        last = tr.step()["ppo/prey/bc"]
    print(f"{loss}: BC term {first:.4f} -> {last:.4f}")
    if loss == "mse":
        assert last < 0.5 * first
    else:  # the log-likelihood of the constant expert action rises (NLL may go below 0)
        assert last < first - 1.0


def test_ppo_world_steps_keeps_worlds_alive_until_their_lifetime_ends():
    arena, pols, tr = make(world_steps=36)  # horizon 12: lifetimes of 1..3 iterations
    g = torch.Generator().manual_seed(5)
    a, b = arena.random_state((24,), 20.0, g), arena.random_state((24,), 20.0, g)
    assert tr._live_worlds(a) is a  # the first iteration starts every world fresh
    assert set(tr.worlds["left"].tolist()) <= {1, 2, 3}
    left = torch.tensor([0, 1, 2] * 8)
    tr.worlds = {"state": a, "left": left.clone()}
    out = tr._live_worlds(b)
    restart = left == 0
    assert torch.equal(out.pos[restart], b.pos[restart]) and torch.equal(out.pos[~restart], a.pos[~restart])
    assert torch.equal(out.heading[~restart], a.heading[~restart])
    assert torch.equal(tr.worlds["left"][~restart], left[~restart])
    assert set(tr.worlds["left"][restart].tolist()) <= {1, 2, 3}
    # through collect: a world that lives on starts where its last iteration ended
    tr2 = make(world_steps=36)[2]
    tr2.collect()
    end, alive = tr2.worlds["state"], tr2.worlds["left"] > 0
    seen = {}
    real = tr2._live_worlds

    def spy(fresh):
        seen["start"] = real(fresh)
        return seen["start"]

    tr2._live_worlds = spy
    tr2.collect()
    assert alive.any() and torch.equal(seen["start"].pos[alive], end.pos[alive])


def test_ppo_world_steps_resume_is_bit_identical_and_bad_values_are_refused():
    arena, pols, tr = make(world_steps=24)
    tr.step()
    state = copy.deepcopy(tr.state_dict())
    assert state["worlds"]["pos"].shape == (24, arena.n_agents, 2)
    pols_b = copy.deepcopy(pols)
    tr_b = PPOTrainer(arena, pols_b, turn_left_reward, init_fn(arena), {**CFG, "world_steps": 24},
                      torch.Generator().manual_seed(999))
    tr_b.load_state_dict(state)
    for _ in range(2):
        assert tr.step() == tr_b.step()
    assert torch.equal(flat_params(pols), flat_params(pols_b))
    for bad in (6, 30):
        with pytest.raises(ValueError, match="trainer.world_steps must be a multiple of trainer.horizon=12"):
            PPOConfig.from_cfg({"horizon": 12, "world_steps": bad})


def test_ppo_max_transitions_caps_the_epochs_per_role_and_still_learns():
    # 24 worlds x 12 steps x 4 prey = 1152 valid transitions; capped at 512 with minibatch 128
    arena, pols, tr = make(max_transitions={"prey": 512}, minibatch=128, epochs=2)
    before = mean_action(arena, pols)
    for _ in range(6):
        stats = tr.step()
    assert stats["ppo/prey/transitions"] == 512.0
    assert stats["ppo/prey/adam_steps"] == 2 * (512 // 128)
    assert mean_action(arena, pols) > before + 0.08
    _, _, full = make(minibatch=128, epochs=2)
    s = full.step()
    assert s["ppo/prey/transitions"] == 24 * 12 * 4 and s["ppo/prey/adam_steps"] == 2 * 9


@pytest.mark.parametrize("bad", [0, -3, 2.5, {"prey": 0}, {"fish": 100}])
def test_ppo_max_transitions_bad_values_name_the_key(bad):
    with pytest.raises(ValueError, match="trainer.max_transitions"):
        PPOConfig.from_cfg({"max_transitions": bad})


def test_ppo_logs_how_far_each_step_moves_the_policy():
    _, _, tr = make(epochs=4)
    moved = tr.step()
    assert 0.0 < moved["ppo/prey/clip_fraction"] <= 1.0 and moved["ppo/prey/kl_approx"] > 0.0
    _, _, still = make(lr=0.0, epochs=4)
    s = still.step()  # no update: every ratio stays 1
    assert s["ppo/prey/clip_fraction"] == 0.0 and abs(s["ppo/prey/kl_approx"]) < 1e-6


def test_ppo_logs_the_action_scale_the_rollout_sampled_with():
    _, pols, tr = make(lr=0.0)
    base = tr.step()["ppo/prey/action_scale"]
    with torch.no_grad():  # raise every neighbour's sigma: the pooled scale must follow
        pols["prey"].pin.linears[-1].bias[1] += 2.0
    louder = tr.step()["ppo/prey/action_scale"]
    assert 0.0 < base < louder, (base, louder)


def test_ppo_per_role_learning_rate_moves_only_the_roles_given_one():
    _, pols, tr = make(lr={"predator": 0.0, "prey": 1e-2})
    pred0 = torch.nn.utils.parameters_to_vector(pols["predator"].parameters()).clone()
    prey0 = torch.nn.utils.parameters_to_vector(pols["prey"].parameters()).clone()
    tr.step()
    assert torch.equal(torch.nn.utils.parameters_to_vector(pols["predator"].parameters()), pred0)
    assert not torch.equal(torch.nn.utils.parameters_to_vector(pols["prey"].parameters()), prey0)


def test_ppo_per_role_minibatch_gives_the_lone_predator_more_adam_steps():
    # 24 worlds x 12 steps: 288 predator transitions (1 per world), 1152 prey transitions (4)
    _, pols, one = make(minibatch=288, epochs=2)
    s = one.step()
    assert s["ppo/predator/adam_steps"] == 2 * 1 and s["ppo/prey/adam_steps"] == 2 * (1152 // 288)
    _, pols_b, split = make(minibatch={"predator": 32, "prey": 288}, epochs=2)
    s = split.step()
    assert s["ppo/predator/adam_steps"] == 2 * (288 // 32) and s["ppo/prey/adam_steps"] == 2 * 4
    # the prey's update is the same; the predator's is not
    torch.testing.assert_close(flat_params({"prey": pols_b["prey"]}), flat_params({"prey": pols["prey"]}))
    assert not torch.equal(flat_params({"predator": pols_b["predator"]}),
                           flat_params({"predator": pols["predator"]}))


@pytest.mark.parametrize("bad", [0, 2.5, {"prey": 0}, {"fish": 64}, True])
def test_ppo_bad_minibatch_names_the_key(bad):
    with pytest.raises(ValueError, match="trainer.minibatch"):
        PPOConfig.from_cfg({"minibatch": bad})


def test_ppo_minibatch_mapping_must_size_every_trained_role():
    with pytest.raises(ValueError, match=r"trainer.minibatch = .* names no size for \['prey'\]"):
        make(minibatch={"predator": 32})
    _, _, tr = make(minibatch={"predator": 32}, roles=["predator"])  # the prey not trained here
    assert tr.step()["ppo/predator/adam_steps"] == 8 * (288 // 32)


@pytest.mark.parametrize("bad", [-1.0, {"prey": -1e-3}, {"fish": 1e-3}, "fast"])
def test_ppo_bad_learning_rate_names_the_key(bad):
    with pytest.raises(ValueError, match="trainer.lr"):
        PPOConfig.from_cfg({"lr": bad})


def test_ppo_target_kl_stops_a_roles_epochs_before_the_step_past_it():
    # 24 worlds x 12 steps x 4 prey = 1152 transitions, minibatch 128, 4 epochs: 36 steps
    _, pols, tr = make(target_kl={"prey": 1e-9}, minibatch=128, epochs=4)
    s = tr.step()
    # TorchRL's kl_approx is the plain estimator mean(log pi_old - log pi), which may dip below
    # zero on one minibatch, so the stop may come a step or two after the first
    assert s["ppo/prey/stopped_early"] == 1.0 and 1.0 <= s["ppo/prey/adam_steps"] < 36.0
    assert s["ppo/prey/kl_at_stop"] > 1.5e-9
    # a target never reached: the same steps and parameters as no target at all
    _, pols_a, loose = make(target_kl={"prey": 1e9}, minibatch=128, epochs=4)
    _, pols_b, free = make(minibatch=128, epochs=4)
    sa, sb = loose.step(), free.step()
    assert sa["ppo/prey/stopped_early"] == 0.0 and sa["ppo/prey/adam_steps"] == 36.0
    assert "ppo/prey/stopped_early" not in sb and sb["ppo/prey/adam_steps"] == 36.0
    assert torch.equal(flat_params(pols_a), flat_params(pols_b))


def test_ppo_with_a_target_kl_still_learns():
    arena, pols, tr = make(target_kl=0.05)
    before = mean_action(arena, pols)
    for _ in range(6):
        stats = tr.step()
    assert mean_action(arena, pols) > before + 0.08
    assert stats["ppo/prey/adam_steps"] >= 1.0


@pytest.mark.parametrize("bad", [0, -0.01, "small", True, {"prey": 0.0}, {"fish": 0.02}])
def test_ppo_target_kl_bad_values_name_the_key(bad):
    with pytest.raises(ValueError, match="trainer.target_kl"):
        PPOConfig.from_cfg({"target_kl": bad})


def test_ppo_entropy_bonus_per_role_keeps_the_noise_up():
    """trainer.entropy_coef per role: the prey's bonus keeps their action noise above the
    run without it (the turn-left reward otherwise narrows it); bad values name the key."""
    scales = {}
    for name, ent in (("off", 0.0), ("prey", {"prey": 0.5})):
        _, _, tr = make(entropy_coef=ent)
        for _ in range(5):
            s = tr.step()
        scales[name] = s["ppo/prey/action_scale"]
        assert (s["ppo/prey/loss_entropy"] != 0.0) == (name == "prey")
        assert s["ppo/predator/loss_entropy"] == 0.0
    assert scales["prey"] > 1.2 * scales["off"], scales
    for bad in (-0.1, {"prey": "x"}, True):
        with pytest.raises(ValueError, match="trainer.entropy_coef"):
            PPOConfig.from_cfg({"entropy_coef": bad})


def test_ppo_anchor_kl_holds_the_policy_near_where_it_started():
    """trainer.anchor_kl: against the turn-left reward, the anchored prey move less and keep
    their starting noise; the weight 0 default is bit-identical to no anchor."""
    moved, scale = {}, {}
    for name, w in (("free", 0.0), ("anchored", {"prey": 5.0})):
        arena, pols, tr = make(anchor_kl=w)
        p0 = flat_params(pols).clone()
        before = mean_action(arena, pols)
        first = tr.step()
        for _ in range(5):
            s = tr.step()
        moved[name] = mean_action(arena, pols) - before
        scale[name] = (first["ppo/prey/action_scale"], s["ppo/prey/action_scale"])
        assert ("ppo/prey/anchor_kl" in s) == (name == "anchored")
        if name == "anchored":
            assert s["ppo/prey/anchor_kl"] > 0.0 and "ppo/predator/anchor_kl" not in s
            assert not torch.equal(flat_params(pols), p0)  # it still learns
    print(f"mean-action change {moved}, action scale first/last {scale}")
    assert moved["free"] > 0.08 and moved["anchored"] < 0.5 * moved["free"], moved
    s_free, s_anch = scale["free"][1] / scale["free"][0], scale["anchored"][1] / scale["anchored"][0]
    assert abs(s_anch - 1.0) < abs(s_free - 1.0), scale
    # weight 0 is the plain trainer, bit for bit
    _, pa, ta = make(anchor_kl=0.0)
    _, pb, tb = make()
    for _ in range(2):
        ta.step(), tb.step()
    assert torch.equal(flat_params(pa), flat_params(pb))
    for bad in (-1.0, {"prey": "x"}, True):
        with pytest.raises(ValueError, match="trainer.anchor_kl"):
            PPOConfig.from_cfg({"anchor_kl": bad})


def test_ppo_resume_keeps_the_anchor():
    _, pols, tr = make(anchor_kl={"prey": 1.0})
    start = copy.deepcopy(tr.anchors["prey"].state_dict())
    tr.step()
    state = copy.deepcopy(tr.state_dict())
    arena_b, pols_b, tr_b = make(anchor_kl={"prey": 1.0}, seed=3)
    for r in pols:  # the resumed run is built around the trained weights, not the start
        pols_b[r].load_state_dict(pols[r].state_dict())
    tr_b = PPOTrainer(arena_b, pols_b, turn_left_reward, init_fn(arena_b),
                      {**CFG, "anchor_kl": {"prey": 1.0}}, torch.Generator().manual_seed(3))
    tr_b.load_state_dict(state)
    for k, v in start.items():
        assert torch.equal(tr_b.anchors["prey"].state_dict()[k], v)


def test_ppo_anchor_kl_reuses_the_loss_forward_and_matches_a_recomputed_kl(monkeypatch):
    """The KL anchor reads the law the PPO loss computed on the minibatch and the start's law
    computed once per iteration; the update equals one that runs both policies again on every
    minibatch (the implementation before session 32), up to float rounding. Plain SGD stands in
    for Adam here, so that equal gradients give equal weights (Adam's normalised step turns
    rounding-level differences of near-zero gradients into steps of the learning rate)."""
    def recomputed(self, role, td):
        loc, scale = self.policies[role].distribution(td["x"], td["mask"])
        with torch.no_grad():
            loc0, scale0 = self.anchors[role].distribution(td["x"], td["mask"])
        n = torch.distributions.Normal
        return torch.distributions.kl_divergence(n(loc, scale), n(loc0, scale0)).mean()

    monkeypatch.setattr(torch.optim, "Adam", lambda params, lr: torch.optim.SGD(params, lr=lr))
    w = {"predator": 0.5, "prey": 5.0}
    _, p0, _ = make(anchor_kl=w)
    _, pa, ta = make(anchor_kl=w)
    sa = [ta.step() for _ in range(3)]
    with monkeypatch.context() as m:
        m.setattr(PPOTrainer, "_anchor_kl", recomputed)
        _, pb, tb = make(anchor_kl=w)
        sb = [tb.step() for _ in range(3)]
    moved = float((flat_params(pa) - flat_params(p0)).abs().max())
    assert moved > 1e-3  # the update ran
    torch.testing.assert_close(flat_params(pa), flat_params(pb), rtol=0, atol=1e-6)
    for r in ("predator", "prey"):
        assert sa[-1][f"ppo/{r}/anchor_kl"] > 0
        assert sa[-1][f"ppo/{r}/anchor_kl"] == pytest.approx(sb[-1][f"ppo/{r}/anchor_kl"], rel=1e-4)
    # a loss that never ran its actor on the minibatch is an error, not a stale KL
    ta.gaussians["prey"].last = None
    with pytest.raises(RuntimeError, match="did not run its actor"):
        ta._anchor_kl("prey", {"anchor_loc": torch.zeros(3, 1)})
