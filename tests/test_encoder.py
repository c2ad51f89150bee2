"""Transition encoder (§4.2.1), augmentations (§4.2.2.1) and VICReg (§4.2.2)."""

import pytest
import torch
from omegaconf import OmegaConf

from ppgail.models.encoder import TransitionEncoder, transition_mask
from ppgail.train.augment import (
    add_state_noise,
    augment_view,
    feature_dropout,
    neighbour_dropout,
)
from ppgail.train.vicreg import fit_encoder, vicreg_terms


def _windows(b=4, t=3, a=3, n=5, f=5, seed=0, flag=True):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(b, t, a, n, f, generator=g) * 2 - 1
    mask = torch.rand(b, t, a, n, generator=g) > 0.25
    if flag:
        x[..., 0] = 0.0
        x[..., 0, 0] = 1.0  # predator row first
    x = x * mask[..., None]
    return x, mask


def test_shapes_transition_structure_and_masks():
    torch.manual_seed(0)
    enc = TransitionEncoder(5, embed_dim=6, z_dim=3, hidden=8)
    x, mask = _windows()
    h = enc(x, mask)
    assert h.shape == (4, 2, 3, 6) and enc.out_dim == 6
    z = enc.states(x, mask)
    assert z.shape == (4, 3, 3, 3)
    torch.testing.assert_close(h[..., :3], z[:, :-1])
    torch.testing.assert_close(h[..., 3:], z[:, 1:] - z[:, :-1])
    # masked neighbours cannot change the output, bit for bit
    x2 = x.clone()
    x2[~mask] = 50.0
    assert torch.equal(enc(x2, mask), h)


def test_absent_focal_agents_are_finite_and_zeroed():
    enc = TransitionEncoder(4, embed_dim=6, z_dim=3, hidden=8)
    x, mask = _windows(f=4, flag=False)
    agent_mask = torch.ones(4, 3, 3, dtype=torch.bool)
    agent_mask[0, 1, 2] = False  # focal 2 absent in frame 1 of window 0
    mask[0, 1, 2] = False
    x[0, 1, 2] = float("nan")  # whatever the tensor holds there
    h = enc(x, mask, agent_mask)
    assert torch.isfinite(h).all()
    valid = transition_mask(agent_mask)
    assert not valid[0, 0, 2] and not valid[0, 1, 2] and valid[0, 0, 1]
    assert torch.all(h[~valid] == 0)
    with pytest.raises(ValueError, match="action channel"):
        enc(torch.zeros(2, 3, 3, 5, 5), torch.ones(2, 3, 3, 5, dtype=torch.bool))


def test_augmentations_respect_flag_and_masks():
    x, mask = _windows(b=64, t=4, a=4, n=8)
    g = torch.Generator().manual_seed(0)
    xn = add_state_noise(x, 0.1, mask, flag_channel=0, generator=g)
    assert torch.equal(xn[..., 0], x[..., 0])  # flag untouched
    assert torch.all(xn[~mask] == 0)  # masked rows stay zero
    assert (xn[..., 1:] - x[..., 1:])[mask].std() == pytest.approx(0.1, rel=0.1)
    # neighbour dropout: about 10 %, the same neighbours in every frame of a window
    full = torch.ones_like(mask)
    _, m2 = neighbour_dropout(x, full, 0.1, generator=g)
    assert 0.07 < 1 - m2.float().mean() < 0.13
    assert torch.equal(m2, m2[:, :1].expand_as(m2))
    # feature dropout: whole channels of a focal agent, never the flag
    xf = feature_dropout(torch.ones_like(x), 0.3, flag_channel=0, generator=g)
    assert torch.all(xf[..., 0] == 1)
    per_chan = xf.amax(dim=(1, 3)) == xf.amin(dim=(1, 3))  # constant over frames/neighbours
    assert per_chan.all() and (xf == 0).any()
    xa, ma = augment_view(x, mask, 0.05, 0.1, 0.05, flag_channel=0, generator=g)
    assert torch.equal(xa[..., 0] * ma, x[..., 0] * ma) and not (ma & ~mask).any()
    assert torch.all(xa[~ma] == 0)


def test_vicreg_terms_known_values():
    g = torch.Generator().manual_seed(0)
    z = torch.randn(4096, 8, generator=g)
    t = vicreg_terms(z, z.clone(), variance_target=1.0)
    assert t["invariance"] == 0
    assert t["variance"] < 0.03  # std ~ 1: hinge inactive
    assert t["covariance"] < 0.01  # independent dimensions
    const = torch.zeros(16, 8)
    t = vicreg_terms(const, const, variance_target=1.0)
    assert t["variance"] == pytest.approx(1 - 1e-2, abs=1e-4)  # relu(1 - sqrt(eps))
    corr = torch.randn(4096, 1, generator=g).expand(4096, 8)
    assert vicreg_terms(corr, corr)["covariance"] > 5  # fully correlated dimensions


def test_vicreg_on_tiny_dataset_does_not_collapse():
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    # a tiny "trajectory" set: neighbours drifting around each focal agent
    b, t, a, n = 24, 4, 3, 5
    base = torch.rand(b, 1, a, n, 4, generator=g) * 2 - 1
    drift = torch.randn(b, 1, a, n, 4, generator=g) * 0.1
    x = base + drift * torch.arange(t).view(1, t, 1, 1, 1)
    mask = torch.rand(b, t, a, n, generator=g) > 0.1
    x = x * mask[..., None]
    agent_mask = torch.ones(b, t, a, dtype=torch.bool)
    cfg = OmegaConf.create({
        "embed_dim": 8, "z_dim": 4, "hidden": 16, "projector": [16, 16], "epochs": 40,
        "batch_size": 8, "lr": 3e-3,
        "weights": {"invariance": 25.0, "variance": 25.0, "covariance": 1.0},
        "variance_target": 1.0,
        "augment": {"state_noise": 0.02, "neighbour_dropout": 0.1, "feature_dropout": 0.05},
    })
    logged = []

    class Tracker:
        def log_metrics(self, m, step=None):
            logged.append(m)

    res = fit_encoder(x, mask, agent_mask, torch.arange(18), torch.arange(18, 24), cfg,
                      role="prey", tracker=Tracker(), generator=g, progress=False)
    first, last = res.history[0], res.history[-1]
    print(f"VICReg embedding std {first['embedding_std']:.3f} -> {last['embedding_std']:.3f}, "
          f"loss {first['loss']:.3f} -> {last['loss']:.3f}")
    assert last["embedding_std"] > 0.5 * cfg.variance_target
    assert last["variance"] < 0.5 * first["variance"]
    assert last["loss"] < first["loss"]
    assert {"encoder/prey/invariance", "encoder/prey/variance", "encoder/prey/covariance",
            "encoder/prey/loss", "encoder/prey/embedding_std", "encoder/prey/val_loss"} <= set(logged[-1])
    assert not any(p.requires_grad for p in res.encoder.parameters())  # frozen


def test_checkpointed_chunks_give_the_same_values_and_gradients():
    torch.manual_seed(0)
    enc = TransitionEncoder(5, embed_dim=6, z_dim=3, hidden=8)
    x, mask = _windows(b=6, t=3, a=3, n=5)
    res = []
    for chunk_rows in (10**9, 45):  # whole batch vs one window (45 rows) per chunk
        enc.chunk_rows = chunk_rows
        enc.zero_grad()
        h = enc(x, mask)
        (h ** 2).sum().backward()
        res.append((h.detach(), [p.grad.clone() for p in enc.parameters()]))
    torch.testing.assert_close(res[0][0], res[1][0], rtol=1e-6, atol=1e-7)
    for ga, gb in zip(res[0][1], res[1][1], strict=True):
        torch.testing.assert_close(ga, gb, rtol=1e-5, atol=1e-7)


def test_pooling_after_the_affine_last_layer_equals_the_definition():
    """``pool`` applies the embedding MLP's last (affine) layer after the attention sum:
    values and gradients must equal sum_n w_n embed(x_n) of §4.2.1, and a focal without
    neighbours still pools to exactly zero."""
    torch.manual_seed(1)
    enc = TransitionEncoder(5, embed_dim=6, z_dim=3, hidden=8)
    x, mask = _windows(b=3, t=2, a=4, n=6, seed=3)
    mask[0, 0, 1] = False  # no neighbour at all

    def reference(x, mask):
        xm = x.masked_fill(~mask[..., None], 0.0)
        logits = enc.attn(xm)[..., 0].masked_fill(~mask, float("-inf"))
        logits = torch.where(mask.any(-1, keepdim=True), logits, torch.zeros(()))
        w = torch.softmax(logits, -1).masked_fill(~mask, 0.0)
        return (w[..., None] * enc.embed(xm)).sum(-2)

    out = []
    for fn in (enc.pool, reference):
        enc.zero_grad()
        p = fn(x, mask)
        (p.sin()).sum().backward()
        pooling = [*enc.attn.parameters(), *enc.embed.parameters()]
        out.append((p.detach(), [q.grad.clone() for q in pooling]))
    torch.testing.assert_close(out[0][0], out[1][0], rtol=1e-5, atol=1e-6)
    for ga, gb in zip(out[0][1], out[1][1], strict=True):
        torch.testing.assert_close(ga, gb, rtol=1e-5, atol=1e-6)
    assert torch.all(out[0][0][0, 0, 1] == 0)


def test_inference_chunks_give_the_same_values():
    torch.manual_seed(0)
    enc = TransitionEncoder(5, embed_dim=6, z_dim=3, hidden=8).freeze()
    x, mask = _windows(b=6, t=3, a=3, n=5)
    with torch.no_grad():
        enc.infer_rows = 10**9
        whole = enc(x, mask)
        enc.infer_rows = 7  # one focal agent (5 rows) per chunk: 54 chunks
        chunked = enc(x, mask)
    torch.testing.assert_close(chunked, whole, rtol=1e-6, atol=1e-7)
