"""Modular policy (thesis §4.1): masks, aggregation, population batching, flat round trip."""

import pytest
import torch

from ppgail.models.mlp import batched_layers, bias_relu_
from ppgail.models.policy import ModularPolicy, aggregate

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


@pytest.mark.parametrize("deterministic", [True, False])
def test_masked_neighbours_do_not_change_the_action_bit_for_bit(deterministic):
    torch.manual_seed(0)
    pol = ModularPolicy(5, HIDDEN)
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


def test_garbage_in_masked_rows_cannot_reach_the_gradients():
    pol = ModularPolicy(5, HIDDEN)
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


@pytest.mark.parametrize("block", [None, 1, 2, 64])
def test_population_equals_separate_forward_passes(block):
    torch.manual_seed(0)
    pol = ModularPolicy(5, HIDDEN)
    p = 5
    pin, an = _population(pol, p)
    x, mask = _inputs(shape=(3, 4), n=7, p=p)
    noise = torch.randn(mask.shape, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        det = pol.population_forward(pin, an, x, mask, deterministic=True, block=block)
        sto, att = pol.population_forward(pin, an, x, mask, noise=noise, block=block,
                                          return_attention=True)
    for k in range(p):
        q = ModularPolicy(5, HIDDEN)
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
