import torch

from ppgail.train import es
from ppgail.train.stabilisers import es_clip


def test_ask_returns_mirrored_pairs():
    st = es.init_state(torch.zeros(5) + 1.0, lr=0.1, sigma=0.3, num_perturbations=4)
    st, cand = es.ask(st, torch.Generator().manual_seed(0))
    assert cand.shape == (8, 5)
    # rows i and i+n are theta +/- sigma*eps_i: their mean is theta
    torch.testing.assert_close((cand[:4] + cand[4:]) / 2, torch.ones(4, 5))
    torch.testing.assert_close(cand[:4] - 1.0, 0.3 * st.eps)


def test_eq9_step_without_rank_normalisation():
    st = es.init_state(torch.zeros(3), lr=0.5, sigma=0.1, num_perturbations=2, rank_normalise=False)
    st, cand = es.ask(st, torch.Generator().manual_seed(1))
    fit = torch.tensor([1.0, 2.0, 0.0, -1.0])  # R+ = [1, 2], R- = [0, -1]
    new, info = es.tell(st, fit)
    expected = 0.5 / (2 * 0.1 * 2) * (torch.tensor([1.0, 3.0]) @ st.eps)
    torch.testing.assert_close(new.theta, expected)
    assert abs(info.step_norm - float(expected.norm())) < 1e-6
    assert abs(info.reward_diff_std - float(torch.tensor([1.0, 3.0]).std(unbiased=False))) < 1e-6


def test_centred_ranks():
    r = es.centred_ranks(torch.tensor([10.0, -3.0, 5.0]))
    torch.testing.assert_close(r, torch.tensor([0.5, -0.5, 0.0]))


def test_es_converges_on_quadratic():
    target = torch.tensor([1.0, -2.0, 0.5, 3.0])
    st = es.init_state(torch.zeros(4), lr=0.02, sigma=0.1, num_perturbations=16)
    g = torch.Generator().manual_seed(0)
    start = float(target.norm())
    for _ in range(300):
        st, cand = es.ask(st, g)
        st, _ = es.tell(st, -((cand - target) ** 2).sum(1))
        st = es.decay(st, 0.995)
    assert float((st.theta - target).norm()) < 0.05 * start


def test_es_clip_bounds_the_step():
    theta = torch.ones(4)
    step = torch.full((4,), 10.0)
    out = es_clip(step, theta, alpha=0.05)
    assert abs(float(out.norm()) - 0.05 * 2.0) < 1e-6
    torch.testing.assert_close(out / out.norm(), step / step.norm())
    small = torch.full((4,), 1e-3)
    torch.testing.assert_close(es_clip(small, theta, 0.05), small)
    st = es.init_state(theta, lr=100.0, sigma=0.01, num_perturbations=3)
    st, cand = es.ask(st, torch.Generator().manual_seed(0))
    new, info = es.tell(st, cand.sum(1), clip=lambda s, t: es_clip(s, t, 0.05))
    assert info.step_norm <= 0.05 * 2.0 + 1e-6 < info.raw_step_norm


def test_tell_rejects_nan_and_state_roundtrip():
    st = es.init_state(torch.zeros(2), lr=0.1, sigma=0.1, num_perturbations=1)
    st, _ = es.ask(st)
    back = es.ESState.from_state_dict(st.state_dict())
    torch.testing.assert_close(back.eps, st.eps)
    try:
        es.tell(st, torch.tensor([float("nan"), 0.0]))
    except FloatingPointError as e:
        assert "non-finite" in str(e)
    else:
        raise AssertionError("NaN fitness accepted")
    d = es.decay(st, 0.5)
    assert d.lr == 0.05 and d.sigma == 0.05


def test_mirrored_pairs_share_initial_states_in_the_batched_rollout():
    from ppgail.models.policy import ModularPolicy
    from ppgail.sim.arena import Arena
    from ppgail.sim.rollout import evaluate_population

    arena = Arena(20.0, 20.0, n_prey=4, n_predators=0, prey_speed=1.0, pred_speed=1.0,
                  step_size=1.0, max_turn=0.5, max_speed=1.0)
    torch.manual_seed(0)
    pol = ModularPolicy(4, hidden=(8, 4, 4))
    g = torch.Generator().manual_seed(0)
    init = arena.random_state((3,), side=8.0, generator=g)  # E = 3 episodes
    st = es.init_state(pol.get_flat("pin"), lr=0.1, sigma=0.5, num_perturbations=2)
    st, cand = es.ask(st, g)
    # members: [+1, +2, -1, -2] and a copy of +1 as member 4
    pin = torch.cat([cand, cand[:1]])
    seen = []

    def score_fn(win, p, block):
        seen.append(win["prey"].x.shape)
        assert block.pos.shape == (15, 3, 4, 2)  # the same frames as states
        # score = mean x-offset of the first neighbour, per member
        s = win["prey"].x[..., 0, 0].reshape(p, -1).sum(1)
        return {"prey": (s, torch.ones(p))}

    res = evaluate_population(arena, {"prey": pol}, {"prey": (pin, None)}, init, 6, 3, score_fn, 5, g)
    assert seen == [(15, 3, 4, 3, 4)] * 2  # P*E windows of T=3 frames, twice
    # every member starts from the same E initial states
    for p in range(5):
        torch.testing.assert_close(res.pos[p, :, 0], init.pos)
    # identical parameters + common action noise -> identical rollouts; mirrored ones differ
    torch.testing.assert_close(res.pos[4], res.pos[0])
    assert not torch.allclose(res.pos[0], res.pos[2])


def test_population_layout_ask_tell_round_trip():
    from ppgail.train.es import ask_population, init_state, tell_population

    states = {f"{r}/{m}": init_state(torch.zeros(d), 0.1, 0.5, 3) for r, d in (("predator", 4), ("prey", 5))
              for m in ("pin", "an")}
    g = torch.Generator().manual_seed(0)
    states, params, pop = ask_population(states, ("predator", "prey"), ("pin", "an"), g)
    assert pop.size == 24 and params["prey"][0].shape == (24, 5)
    # block 2 = prey/pin: only its rows are perturbed; every other row keeps theta (zeros)
    rows = pop.rows(2)
    assert params["prey"][0][rows].abs().sum() > 0
    assert params["prey"][0][: rows.start].abs().sum() == 0 and params["prey"][0][rows.stop :].abs().sum() == 0
    assert params["predator"][1][pop.rows(1)].abs().sum() > 0 and params["predator"][1][pop.rows(2)].abs().sum() == 0
    assert pop.members("prey").tolist() == list(range(12, 24))
    # fitness = +1 for the "+" half of prey/pin: the step follows the mean direction of eps
    fit = {"prey": torch.zeros(24)}
    fit["prey"][rows.start : rows.start + 3] = 1.0
    eps = states["prey/pin"].eps.clone()
    new, infos = tell_population(states, pop, fit, roles=("prey",))
    assert set(infos) == {"prey/pin", "prey/an"}
    assert torch.dot(new["prey/pin"].theta, eps.sum(0)) > 0
    assert torch.equal(new["predator/pin"].theta, states["predator/pin"].theta)  # not told
