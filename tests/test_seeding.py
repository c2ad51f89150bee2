import torch

from ppgail.seeding import derive_seed, generator


def test_named_streams_are_stable_and_independent():
    a = torch.rand(5, generator=generator(3, "policy/prey"))
    b = torch.rand(5, generator=generator(3, "policy/prey"))
    c = torch.rand(5, generator=generator(3, "critic/prey"))
    d = torch.rand(5, generator=generator(4, "policy/prey"))
    assert torch.equal(a, b)
    assert not torch.allclose(a, c) and not torch.allclose(a, d)
    assert derive_seed(0, "x") == derive_seed(0, "x") != derive_seed(0, "y")


def test_generator_leaves_global_rng_alone():
    torch.manual_seed(11)
    ref = torch.rand(3)
    torch.manual_seed(11)
    torch.rand(4, generator=generator(0, "anything"))
    assert torch.equal(torch.rand(3), ref)
