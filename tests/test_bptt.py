import copy

import pytest
import torch
from trainer_helpers import (
    constant_expert,
    flat_params,
    init_fn,
    mean_action,
    tiny_arena,
    tiny_policies,
    turn_left_reward,
)

from ppgail.sim.arena import ArenaState
from ppgail.train.bptt import BPTTConfig, BPTTTrainer, expert_bc_fn
from ppgail.train.gradcommon import NonFiniteError, decide

CFG = dict(worlds=32, horizon=20, bptt_steps=10, lr=3e-2)


def make(lr=3e-2, boundary="reflect", reward=turn_left_reward, **kw):
    arena = tiny_arena(boundary)
    pols = tiny_policies()
    tr = BPTTTrainer(arena, pols, reward, init_fn(arena), {**CFG, "lr": lr, **kw},
                     torch.Generator().manual_seed(0))
    return arena, pols, tr


def test_bptt_learns_to_turn_left_and_not_without_update():
    arena, pols, tr = make()
    before = mean_action(arena, pols)
    for _ in range(15):
        stats = tr.step()
    after = mean_action(arena, pols)
    assert after > before + 0.15, (before, after)
    assert stats["bptt/prey/grad_norm"] > 0 and stats["bptt/agent_transitions"] == 32 * 20 * 5
    arena0, pols0, tr0 = make(lr=0.0)
    p0 = flat_params(pols0).clone()
    for _ in range(3):
        tr0.step()
    assert torch.equal(flat_params(pols0), p0)
    assert abs(mean_action(arena0, pols0) - before) < 1e-6


def test_bptt_gradient_reaches_policy_through_arena_and_reflect_walls():
    """d(reward)/d(params) is finite and non-zero through the kinematics, also for agents
    that hit a reflecting wall (pinned coordinate, mirrored heading)."""
    arena = tiny_arena("reflect")
    pols = tiny_policies()
    pos = torch.tensor([[[49.9, 25.0], [49.8, 20.0], [30.0, 30.0], [20.0, 10.0], [10.0, 40.0]]])
    state = ArenaState.from_positions(pos, torch.zeros(1, 5))  # heading +x: into the wall
    obs = arena.observe(state)
    frames, xs = [obs], []
    for _ in range(3):
        a, _ = decide(arena, obs, pols, generator=torch.Generator().manual_seed(1))
        state = arena.step(state, a)
        obs = arena.observe(state)
        frames.append(obs)
        xs.append(float(state.pos[0, 0, 0].detach()))
    assert xs[0] == 50.0 and xs[1] < 50.0  # clamped at the wall, then reflected back
    from ppgail.train.gradcommon import FrameBuffer

    buf = FrameBuffer(("predator", "prey"))
    for f in frames:
        buf.add(f)
    r, v = turn_left_reward(buf.windows())["prey"]
    (g,) = torch.autograd.grad(r[v].mean(), [next(pols["prey"].parameters())])
    assert torch.isfinite(g).all() and g.abs().sum() > 0


def test_bptt_refuses_periodic_boundary_naming_both_options():
    with pytest.raises(ValueError, match=r"trainer=bptt.*env.boundary=periodic"):
        make(boundary="periodic")
    make(boundary="none")  # smooth: accepted


def test_bptt_resume_is_bit_identical():
    arena, pols, tr = make()
    tr.step()
    state = copy.deepcopy(tr.state_dict())
    pols_b = copy.deepcopy(pols)
    tr_b = BPTTTrainer(arena, pols_b, turn_left_reward, init_fn(arena), CFG,
                       torch.Generator().manual_seed(5))
    tr_b.load_state_dict(state)
    assert tr.step() == tr_b.step() and tr_b.iteration == 2
    assert torch.equal(flat_params(pols), flat_params(pols_b))


def test_bptt_non_finite_reward_names_quantity():
    def bad(win):
        out = turn_left_reward(win)
        r, v = out["predator"]
        out["predator"] = (r / 0.0 * 0.0, v)
        return out

    _, _, tr = make(reward=bad)
    with pytest.raises(NonFiniteError, match="predator reward at iteration 0"):
        tr.step()


def test_bptt_bc_loss_pulls_towards_expert_actions():
    """With only a BC term (zero reward) the policy's actions move to the expert's."""
    arena = tiny_arena()
    g = torch.Generator().manual_seed(3)
    ds = constant_expert(arena, 0.9)

    def zero(win):
        return {r: (w.x[:, 1:, :, 0, 0] * 0.0, w.agent_mask[:, 1:]) for r, w in win.items()}

    pols = tiny_policies()
    tr = BPTTTrainer(arena, pols, zero, init_fn(arena),
                     {**CFG, "bc_weight": 1.0, "horizon": 4, "worlds": 4}, torch.Generator().manual_seed(0),
                     bc_fn=expert_bc_fn(ds, 16))
    first = tr.step()["bptt/prey/bc"]
    for _ in range(25):
        last = tr.step()["bptt/prey/bc"]
    assert last < 0.5 * first
    with pytest.raises(ValueError, match="bc_weight"):
        BPTTTrainer(arena, pols, zero, init_fn(arena), {"bc_weight": 1.0}, g)


def test_bptt_bc_weight_per_role_keeps_the_loss_of_the_named_role_only():
    arena = tiny_arena()
    ds = constant_expert(arena, 0.9)

    def zero(win):
        return {r: (w.x[:, 1:, :, 0, 0] * 0.0, w.agent_mask[:, 1:]) for r, w in win.items()}

    pols = tiny_policies()
    before = [p.detach().clone() for p in pols["predator"].parameters()]
    tr = BPTTTrainer(arena, pols, zero, init_fn(arena),
                     {**CFG, "bc_weight": {"prey": 1.0}, "horizon": 4, "worlds": 4},
                     torch.Generator().manual_seed(0), bc_fn=expert_bc_fn(ds, 16))
    m = tr.step()
    assert "bptt/prey/bc" in m and "bptt/predator/bc" not in m
    # zero reward and no BC term: the predator does not move
    assert all(torch.equal(a, b) for a, b in zip(before, pols["predator"].parameters(), strict=True))


def test_bptt_config_errors():
    with pytest.raises(ValueError, match="trainer.bptt_steps"):
        BPTTConfig.from_cfg({"bptt_steps": 0})
    with pytest.raises(ValueError, match="trainer.bc_weight"):
        BPTTConfig.from_cfg({"bc_weight": {"pray": 1.0}})


@pytest.mark.parametrize("mode", ["embedding", "features", "both", "order"])
def test_bptt_gradient_flows_through_frozen_encoder_and_critic(mode):
    from ppgail.models.critic import Critic
    from ppgail.models.encoder import TransitionEncoder
    from ppgail.train.relational import critic_reward_fn

    torch.manual_seed(0)
    enc = {r: TransitionEncoder(f, 8, 4, 16).freeze() for r, f in (("predator", 4), ("prey", 5))}
    crit = {r: Critic.for_input(mode, e.out_dim, (8, 4)).requires_grad_(False) for r, e in enc.items()}
    c0 = {r: torch.nn.utils.parameters_to_vector(c.parameters()).clone() for r, c in crit.items()}
    arena = tiny_arena()
    pols = tiny_policies()
    p0 = flat_params(pols).clone()
    tr = BPTTTrainer(arena, pols, critic_reward_fn(enc, crit, 1, mode), init_fn(arena),
                     {"worlds": 4, "horizon": 6, "bptt_steps": 3, "lr": 1e-2},
                     torch.Generator().manual_seed(0))
    stats = tr.step()
    assert stats["bptt/prey/grad_norm"] > 0 and stats["bptt/predator/grad_norm"] > 0
    assert not torch.equal(flat_params(pols), p0)
    for r, c in crit.items():  # frozen: untouched
        assert torch.equal(torch.nn.utils.parameters_to_vector(c.parameters()), c0[r])


def test_bptt_last_windows_cover_every_transition_once():
    _, _, tr = make(horizon=25, bptt_steps=10)
    tr.step()
    lens = [w["prey"].x.shape[1] for w in tr.last_windows]
    assert lens == [11, 11, 6] and not tr.last_windows[0]["prey"].x.requires_grad
    torch.testing.assert_close(tr.last_windows[0]["prey"].x[:, -1], tr.last_windows[1]["prey"].x[:, 0])
