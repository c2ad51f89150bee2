"""critic.replay: past generations' policy windows in the critics' batches."""

import pytest
import torch

from ppgail.sim.rollout import Windows
from ppgail.stages import gail as job
from ppgail.train.replay import CriticReplay, policy_batch


def wins(ids, n_agents=(1, 3)):
    """Windows whose every entry is the window's id, per role (predator, prey)."""
    ids = torch.as_tensor(ids, dtype=torch.float32)
    out = {}
    for r, a in zip(("predator", "prey"), n_agents, strict=True):
        x = ids[:, None, None, None, None].expand(len(ids), 4, a, 2, 5).clone()
        out[r] = Windows(x, torch.ones(len(ids), 4, a, 2, dtype=torch.bool),
                         torch.ones(len(ids), 4, a, dtype=torch.bool))
    return out


def ids_of(w: Windows) -> torch.Tensor:
    return w.x[:, 0, 0, 0, 0]


def test_the_buffer_fills_then_replaces_and_keeps_roles_aligned():
    g = torch.Generator().manual_seed(0)
    buf = CriticReplay(size=8, share=0.5, add=3)
    seen = []
    for gen in range(5):  # 3, 6, then 2 free slots + 1 overwrite: every new window is kept
        ids = list(range(100 * gen, 100 * gen + 6))
        buf.add(wins(ids), g)
        seen += ids
        assert len(buf) == min(8, 3 * (gen + 1))
        stored_now = set(ids_of(buf.store["prey"])[:len(buf)].tolist())
        assert len(stored_now & set(ids)) == 3  # the 3 taken this generation are all kept
    stored = ids_of(buf.store["prey"])
    assert set(stored.tolist()) <= set(seen)
    assert len(set(stored.tolist())) == 8                      # no window stored twice
    assert {int(i) // 100 for i in stored} & {3, 4}           # newer generations replaced older ones
    assert torch.equal(stored, ids_of(buf.store["predator"]))  # index i is one window of every role


def test_a_batch_draws_its_share_from_the_buffer_and_nothing_while_empty():
    g = torch.Generator().manual_seed(1)
    buf = CriticReplay(size=16, share=0.25, add=16)
    cur = wins([-1.0] * 10)  # the current generation: id -1
    first = policy_batch(cur, 12, g, replay=buf)
    assert first["prey"].x.shape == (12, 4, 3, 2, 5) and (ids_of(first["prey"]) == -1).all()
    buf.add(wins(list(range(16))), g)
    b = policy_batch(cur, 12, g, replay=buf)
    for r in ("predator", "prey"):
        assert len(b[r]) == 12 and int((ids_of(b[r]) >= 0).sum()) == 3   # round(0.25 * 12)
    assert torch.equal(ids_of(b["prey"]), ids_of(b["predator"]))
    assert b["prey"].mask.shape == (12, 4, 3, 2) and b["prey"].agent_mask.shape == (12, 4, 3)


@pytest.mark.parametrize("kw, key", [({"size": -1}, "size"), ({"size": 2.5}, "size"),
                                      ({"share": 0.0}, "share"), ({"share": 1.5}, "share"),
                                      ({"add": 0}, "add")])
def test_bad_replay_settings_name_the_key(kw, key):
    args = {"size": 8, "share": 0.5, "add": 4, **kw}
    with pytest.raises(ValueError, match=f"critic.replay.{key}"):
        CriticReplay(**args)


def test_off_by_default_and_the_gail_critics_train_on_past_windows(make_cfg):
    tr = job.build(make_cfg("lever=none", "trainer=es"), torch.device("cpu"))
    assert tr.replay is None
    cfg = make_cfg("lever=none", "trainer=es", "critic.replay.size=40", "critic.replay.add=16",
                   "critic.replay.share=1.0")
    tr = job.build(cfg, torch.device("cpu"))
    col = tr.collect_policy()
    m = tr.update_critics(col.windows, 0)        # nothing stored yet: the current windows only
    assert m["critic/replay/windows"] == 16.0
    stored = tr.replay.store["prey"].x[:16].clone()
    # share 1: the next critic steps see only stored windows. Replace the current windows by
    # garbage that the critic would score very differently; the critic's loss must not see it
    junk = {r: Windows(w.x + 1e3, w.mask, w.agent_mask) for r, w in col.windows.items()}
    seen = []
    orig = tr.embed

    def spy(roles, win, std):
        seen.append(win[roles[0]].x.abs().max().item())
        return orig(roles, win, std)

    tr.embed = spy
    m2 = tr.update_critics(junk, 1)
    assert m2["critic/replay/windows"] == 32.0
    assert max(seen) < 1e3                         # no junk window reached the critic
    assert torch.isfinite(torch.tensor(m2["critic/prey/loss"]))
    assert torch.equal(tr.replay.store["prey"].x[:16], stored)
