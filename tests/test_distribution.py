import torch

from ppgail.metrics import distribution as D


def test_mmd_and_sinkhorn_zero_on_identical_and_grow_with_shift():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(128, 6, generator=g)
    y = torch.randn(128, 6, generator=g)
    assert abs(D.mmd_rbf(x, x)) < 0.02
    assert abs(D.sinkhorn(x, x)) < 1e-4
    m = [D.mmd_rbf(x, y + s, bandwidth=2.0) for s in (0.0, 0.5, 1.5)]
    s = [D.sinkhorn(x, y + s) for s in (0.0, 0.5, 1.5)]
    assert m[0] < m[1] < m[2] and s[0] < s[1] < s[2]
    assert abs(m[0]) < 0.02


def test_median_bandwidth_known_value():
    x = torch.tensor([[0.0], [2.0]])
    y = torch.tensor([[4.0], [6.0]])
    # pairwise distances 2,4,6,2,4,2 -> median (torch picks the lower middle) = 2
    assert D.median_bandwidth(x, y) == 2.0


def test_baseline_uses_disjoint_expert_batches():
    seen = []

    def metric(a, b):
        assert len(set(a.tolist()) & set(b.tolist())) == 0
        assert len(a) == len(b) == 10
        seen.append((a, b))
        return {"m": float(len(seen))}

    base = D.mc_baseline(metric, n_total=25, size=10, n_repeats=4, generator=torch.Generator().manual_seed(0))
    assert len(seen) == 4 and base["m"].mean == 2.5
    assert abs(base["m"].std - 1.2909944487358056) < 1e-9
    assert base["m"].within(2.5 + 2 * base["m"].std) and not base["m"].within(10.0)
    try:
        D.disjoint_batches(15, 10)
    except ValueError as e:
        assert "two disjoint batches of 10" in str(e)
    else:
        raise AssertionError


def test_window_and_embedding_samples_pick_one_agent():
    x = torch.arange(2 * 3 * 4 * 2 * 1, dtype=torch.float32).reshape(2, 3, 4, 2, 1)
    mask = torch.ones(2, 3, 4, 2, dtype=torch.bool)
    mask[0, :, 1, 1] = False
    agent = torch.tensor([1, 3])
    s = D.window_samples(x, mask, agent)
    assert s.shape == (2, 6)
    torch.testing.assert_close(s[0], torch.stack([x[0, t, 1, :, 0] * torch.tensor([1.0, 0.0]) for t in range(3)]).reshape(-1))
    h = torch.randn(2, 2, 4, 5)
    e = D.embedding_samples(h, agent)
    assert e.shape == (4, 5)
    torch.testing.assert_close(e[2], h[1, 0, 3])
    am = torch.zeros(2, 3, 4, dtype=torch.bool)
    am[:, :, 2] = True
    assert D.pick_agents(am).tolist() == [2, 2]
