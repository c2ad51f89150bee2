"""Modular policy (thesis §4.1): masks, aggregation, population batching, flat round trip."""

import pytest
import torch

from ppgail.models.mlp import batched_layers, bias_relu_
from ppgail.models.policy import R_MIN, ModularPolicy, aggregate, polar_channels

HIDDEN = (16, 8, 4)


def _inputs(shape=(2, 3), n=6, f=5, seed=0, p=None):
    g = torch.Generator().manual_seed(seed)
    lead = ((p,) if p else ()) + shape
    x = torch.rand(*lead, n, f, generator=g) * 2 - 1
    mask = torch.rand(*lead, n, generator=g) > 0.3
    return x, mask


def _population(pol, p, seed=1, scale=0.3):
    g = torch.Generator().manual_seed(seed)
    pin = pol.get_flat("pin") + scale * torch.randn(p, pol.flat_dim("pin"), generator=g)
    an = pol.get_flat("an") + scale * torch.randn(p, pol.flat_dim("an"), generator=g)
    return pin, an


def test_shapes_range_and_attention_with_masks():
    torch.manual_seed(0)
    pol = ModularPolicy(5, HIDDEN)
    x, mask = _inputs()
    a, w = pol(x, mask, return_attention=True)
    assert a.shape == (2, 3) and w.shape == (2, 3, 6)
    assert ((a >= 0) & (a <= 1)).all()
    assert torch.all(w[~mask] == 0)
    has = mask.any(-1)
    torch.testing.assert_close(w.sum(-1)[has], torch.ones(int(has.sum())))
    # population path, P = 3
    xp, mp = _inputs(p=3)
    pin, an = _population(pol, 3)
    ap, wp = pol.population_forward(pin, an, xp, mp, return_attention=True)
    assert ap.shape == (3, 2, 3) and wp.shape == (3, 2, 3, 6)
    assert torch.all(wp[~mp] == 0)


@pytest.mark.parametrize("inputs", ["raw", "polar"])
@pytest.mark.parametrize("deterministic", [True, False])
def test_masked_neighbours_do_not_change_the_action_bit_for_bit(deterministic, inputs):
    torch.manual_seed(0)
    pol = ModularPolicy(5, HIDDEN, inputs=inputs)
    x, mask = _inputs()
    x2 = x.clone()
    x2[~mask] = torch.randn(int((~mask).sum()), 5) * 100  # garbage in masked rows
    x3 = x.clone()
    x3[~mask] = float("nan")
    outs = []
    for xx in (x, x2, x3):
        g = torch.Generator().manual_seed(7)
        outs.append(pol(xx, mask, deterministic=deterministic, generator=g, return_attention=True))
    for a, w in outs[1:]:
        assert torch.equal(a, outs[0][0]) and torch.equal(w, outs[0][1])
    # the same in the population path
    pin, an = _population(pol, 2)
    xp, mp = _inputs(p=2)
    xp2 = xp.clone()
    xp2[~mp] = 1e3
    res = []
    for xx in (xp, xp2):
        g = torch.Generator().manual_seed(7)
        res.append(pol.population_forward(pin, an, xx, mp, deterministic=deterministic, generator=g))
    assert torch.equal(res[0], res[1])


@pytest.mark.parametrize("inputs", ["raw", "polar"])
def test_garbage_in_masked_rows_cannot_reach_the_gradients(inputs):
    pol = ModularPolicy(5, HIDDEN, inputs=inputs)
    x, mask = _inputs()
    x[~mask] = float("nan")
    pol(x, mask, deterministic=True).sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in pol.parameters())


def test_focal_without_neighbours_goes_straight_without_nan():
    pol = ModularPolicy(4, HIDDEN)
    x, mask = _inputs(f=4)
    mask[0, 1] = False  # no neighbour at all
    x.requires_grad_(True)
    a, w = pol(x, mask, deterministic=False, generator=torch.Generator().manual_seed(0),
               return_attention=True)
    assert a[0, 1].item() == 0.5 and torch.all(w[0, 1] == 0)
    assert torch.isfinite(a).all()
    a.sum().backward()
    assert torch.isfinite(x.grad).all()
    assert all(torch.isfinite(p.grad).all() for p in pol.parameters())
    ap = pol.population_forward(None, None, x.detach()[None], mask[None])
    assert ap[0, 0, 1].item() == 0.5


def test_aggregation_is_equation_7():
    mu = torch.tensor([[1.0, -2.0, 3.0]])
    logits = torch.tensor([[0.0, 1.0, 5.0]])
    mask = torch.tensor([[True, True, False]])
    a, w = aggregate(mu, torch.zeros_like(mu), logits, mask, 1e-3, deterministic=True,
                     return_attention=True)
    e = torch.exp(torch.tensor([0.0, 1.0]))
    ref = torch.sigmoid((e / e.sum() * torch.tensor([1.0, -2.0])).sum())
    torch.testing.assert_close(a[0], ref)
    assert w[0, 2] == 0
    # stochastic: a_i = mu_i + (softplus(s_i) + sigma_min) * eps_i
    noise = torch.tensor([[0.5, -1.0, 2.0]])
    s = torch.tensor([[0.2, -0.3, 0.0]])
    a2 = aggregate(mu, s, logits, mask, 1e-3, noise=noise)
    a_i = mu + (torch.nn.functional.softplus(s) + 1e-3) * noise
    torch.testing.assert_close(a2[0], torch.sigmoid((e / e.sum() * a_i[0, :2]).sum()))


@pytest.mark.parametrize("inputs", ["raw", "polar"])
@pytest.mark.parametrize("block", [None, 1, 2, 64])
def test_population_equals_separate_forward_passes(block, inputs):
    torch.manual_seed(0)
    pol = ModularPolicy(5, HIDDEN, inputs=inputs)
    p = 5
    pin, an = _population(pol, p)
    x, mask = _inputs(shape=(3, 4), n=7, p=p)
    noise = torch.randn(mask.shape, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        det = pol.population_forward(pin, an, x, mask, deterministic=True, block=block)
        sto, att = pol.population_forward(pin, an, x, mask, noise=noise, block=block,
                                          return_attention=True)
    for k in range(p):
        q = ModularPolicy(5, HIDDEN, inputs=inputs)
        q.set_flat("pin", pin[k])
        q.set_flat("an", an[k])
        with torch.no_grad():
            torch.testing.assert_close(det[k], q(x[k], mask[k], deterministic=True),
                                       rtol=1e-5, atol=1e-6)
            a, w = q(x[k], mask[k], noise=noise[k], return_attention=True)
        torch.testing.assert_close(sto[k], a, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(att[k], w, rtol=1e-5, atol=1e-6)


def test_population_with_own_parameters_and_same_generator_stream():
    torch.manual_seed(0)
    pol = ModularPolicy(5, HIDDEN)
    x, mask = _inputs(p=3)
    with torch.no_grad():
        own = pol.population_forward(None, None, x, mask, deterministic=True)
        for k in range(3):
            torch.testing.assert_close(own[k], pol(x[k], mask[k], deterministic=True),
                                       rtol=1e-5, atol=1e-6)
        # one generator draw of the whole [P, ..., N] noise: forward on the stacked input
        # with the same seed draws the same numbers
        a = pol.population_forward(None, None, x, mask, generator=torch.Generator().manual_seed(5))
        b = pol(x, mask, generator=torch.Generator().manual_seed(5))
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    # and the population path is differentiable in the module's parameters
    pol.population_forward(None, None, x, mask, deterministic=True, block=1).sum().backward()
    assert pol.pin[0].weight.grad is not None and torch.isfinite(pol.pin[0].weight.grad).all()


def test_flat_round_trip_and_layout():
    torch.manual_seed(0)
    pol = ModularPolicy(5, HIDDEN)
    for name in ("pin", "an"):
        v = pol.get_flat(name)
        assert v.shape == (pol.flat_dim(name),)
        q = ModularPolicy(5, HIDDEN)
        q.set_flat(name, v)
        assert torch.equal(q.get_flat(name), v)
        # layout: weight [out, in] row-major then bias, per layer
        mod = pol.submodule(name)
        lin0 = mod.linears[0]
        assert torch.equal(v[: lin0.weight.numel()], lin0.weight.flatten())
        layers = batched_layers(torch.stack([v, 2 * v]), mod.shapes)
        for (w, b), lin in zip(layers, mod.linears, strict=True):
            assert torch.equal(w[0], lin.weight) and torch.equal(b[0, :, 0], lin.bias)
            assert torch.equal(w[1], 2 * lin.weight)
    x, mask = _inputs()
    q = ModularPolicy(5, HIDDEN)
    q.set_flat("pin", pol.get_flat("pin"))
    q.set_flat("an", pol.get_flat("an"))
    assert torch.equal(q(x, mask, deterministic=True), pol(x, mask, deterministic=True))
    with pytest.raises(ValueError, match=r"shape \[\d+\]"):
        pol.set_flat("pin", torch.zeros(3))
    with pytest.raises(KeyError, match="pin"):
        pol.get_flat("body")


def test_fused_bias_relu_matches_reference():
    h = torch.randn(2, 3, 7)
    b = torch.randn(2, 3, 1)
    ref = torch.relu(h + b)
    assert torch.equal(bias_relu_(h.clone(), b), ref)


def test_clear_errors_for_bad_input():
    pol = ModularPolicy(5, HIDDEN)
    x, mask = _inputs(f=6)
    with pytest.raises(ValueError, match="state channels only"):
        pol(x, mask)
    x, mask = _inputs()
    with pytest.raises(ValueError, match="mask must have shape"):
        pol(x, mask[..., :-1])
    with pytest.raises(ValueError, match="population members"):
        pin, an = _population(pol, 2)
        pol.population_forward(pin, an, *_inputs(p=3))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_population_matches_cpu():
    torch.manual_seed(0)
    pol = ModularPolicy(5, HIDDEN)
    pin, an = _population(pol, 4)
    x, mask = _inputs(p=4)
    cpu = pol.population_forward(pin, an, x, mask, deterministic=True)
    gpu = pol.cuda().population_forward(pin.cuda(), an.cuda(), x.cuda(), mask.cuda(),
                                        deterministic=True)
    torch.testing.assert_close(gpu.cpu(), cpu, rtol=1e-4, atol=1e-5)


def test_polar_channels_are_log_range_and_unit_bearing():
    # prey rows: flag, dx, dy, vx, vy -> + log r, dx / r, dy / r
    x = torch.tensor([[1.0, 0.03, -0.04, 0.5, 0.0], [0.0, 0.0, 0.0, 0.1, 0.2]])
    out = polar_channels(x, 1)
    assert out.shape == (2, 8) and torch.equal(out[:, :5], x)
    torch.testing.assert_close(out[0, 5:], torch.tensor([torch.log(torch.tensor(0.05)), 0.6, -0.8]))
    # a neighbour on the focal's position: r floored, bearing 0, never NaN
    torch.testing.assert_close(out[1, 5:], torch.tensor([torch.log(torch.tensor(R_MIN)), 0.0, 0.0]))
    # the predator's rows have no flag: (dx, dy) are channels 0, 1
    pol = ModularPolicy(4, HIDDEN, inputs="polar")
    assert pol.xy_offset == 0 and pol.pin.in_features == 7 and pol.in_features == 4


def test_polar_inputs_widen_only_the_networks():
    """``inputs=polar`` changes what the networks see (so the flat size), not the state
    tensors: the input check and the ValueNet's width stay the state channels."""
    raw, polar = ModularPolicy(5, HIDDEN), ModularPolicy(5, HIDDEN, inputs="polar")
    assert polar.flat_dim("pin") - raw.flat_dim("pin") == 3 * HIDDEN[0]
    assert polar.flat_dim("an") - raw.flat_dim("an") == 3 * HIDDEN[0]
    x, mask = _inputs()
    seen = polar.net_input(x, mask)
    torch.testing.assert_close(seen[..., 6:].norm(dim=-1)[mask], torch.ones(int(mask.sum())))
    assert torch.all(seen[~mask] == 0)
    with pytest.raises(ValueError, match=r"must be \[\.\.\., N, 5\]"):
        polar(torch.zeros(2, 6, 8), None)


def test_inputs_from_cfg_checkpoint_kwargs_and_bad_value():
    from omegaconf import OmegaConf

    cfg = OmegaConf.create({"hidden": list(HIDDEN), "sigma_min": 1e-3, "inputs": "polar"})
    pol = ModularPolicy.from_cfg(cfg, 5)
    assert pol.inputs == "polar" and pol.init_kwargs()["inputs"] == "polar"
    again = ModularPolicy(**pol.init_kwargs())
    again.load_state_dict(pol.state_dict())
    x, mask = _inputs()
    assert torch.equal(again(x, mask, deterministic=True), pol(x, mask, deterministic=True))
    # a checkpoint written before the option has no "inputs": the thesis' raw rows
    old = {k: v for k, v in pol.init_kwargs().items() if k != "inputs"}
    assert ModularPolicy(**old).inputs == "raw"
    with pytest.raises(ValueError, match=r"policy.inputs must be one of \['raw', 'polar'\], got 'cartesian'"):
        ModularPolicy.from_cfg(OmegaConf.merge(cfg, {"inputs": "cartesian"}), 5)
    with pytest.raises(ValueError, match="polar needs the"):
        ModularPolicy(2, HIDDEN, inputs="polar")


def _repulsion(n, g):
    """Four neighbours within 0.06 of the focal (3 units of a 50 x 50 arena, in the features'
    arena-diagonal unit); the focal turns away from the nearest one, as a Couzin prey in
    its repulsion zone does."""
    d = (torch.rand(n, 4, 2, generator=g) * 2 - 1) * 0.06
    x = torch.cat([d, torch.rand(n, 4, 2, generator=g) * 2 - 1], -1)
    near = d[torch.arange(n), d.norm(dim=-1).argmin(-1)]
    return x, torch.where(near[:, 1] > 0, 0.1, 0.9)  # neighbour on the left -> turn right


def _fit(inputs, steps=300):
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    pol = ModularPolicy(4, HIDDEN, inputs=inputs)
    opt = torch.optim.Adam(pol.parameters(), 3e-3)
    (x, y), (xv, yv) = _repulsion(2048, g), _repulsion(1024, g)
    for _ in range(steps):
        b = torch.randint(0, 2048, (128,), generator=g)
        loss = ((pol(x[b], None, deterministic=True) - y[b]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float(((pol(xv, None, deterministic=True) - yv) ** 2).mean())


def test_polar_inputs_learn_the_turn_away_from_a_close_neighbour():
    """The reason for ``policy.inputs=polar``: at the scale of a repulsion zone the raw
    ``(dx, dy)`` rows leave the side of the nearest neighbour unresolved in 300 steps (MSE
    at the constant baseline of 0.16), the polar rows learn it."""
    polar, raw = _fit("polar"), _fit("raw")
    assert polar < 0.05, polar
    assert polar < raw / 3, (polar, raw)
