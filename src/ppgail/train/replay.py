"""``critic.replay``: policy windows of past generations in the critics' batches (issue 12).

An adversarial imitation run can cycle: the critic finds the policy's current error, the
policy fixes it by returning to an earlier error the critic no longer sees, and so on. In
this project's predator-prey runs the prey's school swung from BC's tight, over-escaping
school to an expert-like spacing without escape and back (docs/results.md, sessions 8-13).
A critic trained only on the current policy's windows has forgotten the earlier error by
the time the policy returns to it. The remedy used for GANs is a history of generated
samples: Shrivastava et al. (2017, SimGAN §2.3) draw half of each discriminator batch from a
buffer of earlier generators' samples; off-policy adversarial imitation (Kostrikov et al.
2019, DAC) trains the discriminator on a replay buffer.

:class:`CriticReplay` keeps up to ``size`` policy windows per role, the same windows for
every role (index ``i`` is one rollout window of every role), on the windows' device.
After each generation's critic steps it takes ``add`` random windows of that generation;
once it is full, each new window overwrites a random slot, so a window's age in the buffer
is geometric (mean about ``size / add`` generations). Each critic batch then draws
``round(share * batch)`` windows from the buffer and the rest from the current
generation (:func:`policy_batch`, which also draws the critics' batches without a buffer).
The buffer lives in memory: a resumed run starts it empty (it is a training aid, not a
result; docs/training.md).
"""

from __future__ import annotations

import torch

from ppgail.sim.rollout import Windows


class CriticReplay:
    """A random-replacement buffer of per-role :class:`Windows` (module docstring)."""

    def __init__(self, size: int, share: float, add: int):
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"critic.replay.size must be an integer >= 1 (0 or null: off), got {size!r}")
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0.0 < float(share) <= 1.0:
            raise ValueError(f"critic.replay.share must be in (0, 1], got {share!r}")
        if isinstance(add, bool) or not isinstance(add, int) or add < 1:
            raise ValueError(f"critic.replay.add must be an integer >= 1, got {add!r}")
        self.size, self.share, self.add_n = int(size), float(share), int(add)
        self.store: dict[str, Windows] | None = None
        self.n = 0          # filled slots

    @classmethod
    def from_cfg(cls, node) -> CriticReplay | None:
        """``critic.replay`` -> a buffer, or None when it is absent or ``size`` is 0 / null."""
        if node is None or not node.get("size"):
            return None
        return cls(node.get("size"), node.get("share", 0.5), node.get("add", 64))

    def __len__(self) -> int:
        return self.n

    def add(self, win: dict[str, Windows], generator: torch.Generator) -> None:
        """Take ``add`` random windows (all of them if fewer) of one generation."""
        n_new = len(next(iter(win.values())))
        k = min(self.add_n, n_new, self.size)
        pick = torch.randperm(n_new, generator=generator)[:k]
        if self.store is None:
            self.store = {r: Windows(*(torch.zeros((self.size, *t.shape[1:]), dtype=t.dtype,
                                                   device=t.device)
                                       for t in (w.x, w.mask, w.agent_mask)))
                          for r, w in win.items()}
        if set(win) != set(self.store):
            raise ValueError(f"critic.replay holds roles {sorted(self.store)}, got {sorted(win)}")
        free = min(k, self.size - self.n)
        slots = torch.arange(self.n, self.n + free)
        if k > free:  # full: overwrite random earlier slots (distinct within one generation)
            slots = torch.cat([slots, torch.randperm(self.n, generator=generator)[:k - free]])
        for r, w in win.items():
            s = self.store[r]
            src = w.index(pick.to(w.x.device))
            dst = slots.to(s.x.device)
            s.x[dst], s.mask[dst], s.agent_mask[dst] = src.x, src.mask, src.agent_mask
        self.n += free


def policy_batch(win: dict[str, Windows], batch: int, generator: torch.Generator,
                 sampler=None, replay: CriticReplay | None = None) -> dict[str, Windows]:
    """``batch`` policy windows per role for one critic step: ``round(replay.share * batch)``
    from the buffer (none without one, or while it is empty), the rest from the current
    generation's ``win``, uniformly or by ``sampler`` (a
    :class:`~ppgail.train.stratify.StratifiedSampler` over ``win``; the buffer's part is
    uniform). Without a replay this is one uniform (or stratified) draw of ``batch``."""
    n_old = min(round(replay.share * batch), batch) if replay is not None and replay.n else 0
    cur = (sampler.sample(batch - n_old, generator) if sampler is not None else
           torch.randint(len(next(iter(win.values()))), (batch - n_old,), generator=generator))
    old = torch.randint(replay.n, (n_old,), generator=generator) if n_old else None
    out = {}
    for r, w in win.items():
        out[r] = w.index(cur.to(w.x.device))
        if old is not None:
            past = replay.store[r].index(old.to(replay.store[r].x.device))
            out[r] = Windows(*(torch.cat([getattr(out[r], f), getattr(past, f)])
                               for f in ("x", "mask", "agent_mask")))
    return out
