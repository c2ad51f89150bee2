"""Attack-stratified sampling of expert windows (``trainer.stratify``, issue 12).

In Couzin predator-prey data the predator is close to a prey in a minority of windows, so
uniform batches (and uniform rollout start states) hold few attacks and the critic barely
sees the chase. A window is an **attack** window when, at some frame, the predator and a
prey are both present and closer than ``trainer.stratify.radius`` (arena units). The
:class:`StratifiedSampler` draws a fixed share of attack windows per batch:
``round(n * attack_share)`` attack windows and the rest from the other windows, each
uniformly with replacement, in shuffled order. Use the same sampler for the expert critic
batches and for the rollout start states (frame 0 of the drawn windows, e.g.
:func:`ppgail.sim.rollout.initial_state`), so policy and expert batches are stratified
alike. ``attack_share: null`` keeps today's ``ExpertDataset.sample`` (weights from
``expert.attack_weight``): :func:`sampler_from_cfg` then returns None.

Policy windows carry features, not positions: :func:`window_attack_mask` finds their
attack windows from the predator's neighbour rows (range = ``hypot(dx, dy) * dist_scale``),
the same criterion, and ``StratifiedSampler.from_mask(..., strict=False)`` stratifies a
policy batch, falling back to the other stratum when a rollout produced no attack (or only
attack) windows.

``trainer.stratify.fitness_share`` does for ES fitness what ``attack_share`` does for batches.
In a member's rollouts, only the few threatened prey (and the predator's frames near a prey)
take part in the chase. The plain member mean (thesis eq. 8) lets them vanish among the rest
(issue 12, "Averaging"). With a share ``s``, a member's fitness is ``s * (mean score of its
attack transitions) + (1 - s) * (mean of the others)``, with attacks found by
:func:`attack_transitions`. This reweights the critic's own scores: no term rewards pointing
at the prey or away from the predator, so it counts as pure imitation.

``trainer.stratify.critic_share`` does the same for each critic's **loss** (eq. 13): the
critic's expectations over expert and over policy transitions become ``s * mean(attack
transitions) + (1 - s) * mean(the others)``, each side over its own strata, with attacks
found from the windows themselves by :func:`window_attack_transitions` (a prey transition is
an attack when its predator row is closer than the radius at the first frame; a predator
transition when any present prey row is). The policy's reward is still the critic's score
of each transition; what changes is where the critic spends its capacity: with ``s = 0.5``
and 10 % threatened prey transitions, each of them weighs 9 times more than a prey far
from the predator.

``trainer.stratify.bc_share`` does the same for the BC terms kept during GAIL
(``trainer.bc_weight`` of PPO / BPTT, ``train.bc_weight`` of ES), and ``bc.attack_share`` for
BC pretraining: the squared action error on expert frames becomes ``s * mean(attack frames) +
(1 - s) * mean(the others)`` (:func:`window_attack_frames`), so the anchor to the expert's
actions sits on the threatened prey as much as on the rest of the school. By default
``bc_share`` follows ``bc.attack_share``.
"""

from __future__ import annotations

import torch


def attack_mask(pos: torch.Tensor, present: torch.Tensor, n_predators: int,
                radius: float) -> torch.Tensor:
    """``pos [B, T, A, 2]``, ``present [B, T, A]`` -> ``[B]`` bool: predator (agent 0)
    within ``radius`` of a present prey at some frame."""
    if not float(radius) > 0:
        raise ValueError(f"trainer.stratify.radius must be > 0, got {radius}")
    if not n_predators:
        raise ValueError("trainer.stratify.attack_share needs a predator-prey expert "
                         "(this dataset has no predator)")
    d = (pos[:, :, 1:] - pos[:, :, :1]).norm(dim=-1)  # [B, T, A-1]
    near = (d < float(radius)) & present[:, :, 1:] & present[:, :, :1]
    return near.flatten(1).any(dim=1)


def attack_transitions(pos: torch.Tensor, present: torch.Tensor, n_predators: int,
                       radius: float) -> dict[str, torch.Tensor]:
    """Attack transitions of windows ``pos [B, T, A, 2]``, ``present [B, T, A]`` (agent 0 the
    predator), per role in the critics' layout ``[B, T-1, A_role]``: a prey transition ``t``
    is an attack when that prey is closer than ``radius`` to the present predator at frame
    ``t``; a predator transition when any present prey is (``trainer.stratify.fitness_share``)."""
    if not float(radius) > 0:
        raise ValueError(f"trainer.stratify.radius must be > 0, got {radius}")
    if n_predators != 1:
        raise ValueError("trainer.stratify.fitness_share needs a predator-prey expert with one "
                         f"predator (this one has {n_predators})")
    p = pos[:, :-1]
    d = (p[:, :, 1:] - p[:, :, :1]).norm(dim=-1)                      # [B, T-1, n_prey]
    prey = (d < float(radius)) & present[:, :-1, 1:] & present[:, :-1, :1]
    return {"predator": prey.any(-1, keepdim=True), "prey": prey}


def window_attack_mask(predator_x: torch.Tensor, predator_mask: torch.Tensor, radius: float,
                       dist_scale: float) -> torch.Tensor:
    """Attack windows ``[B]`` from the predator's windows ``x [B, T, 1, N, F]`` (channels
    ``dx, dy, ...`` in arena diagonals) and ``mask [B, T, 1, N]``: some present prey closer
    than ``radius`` at some frame (the criterion of :func:`attack_mask`)."""
    if not float(radius) > 0:
        raise ValueError(f"trainer.stratify.radius must be > 0, got {radius}")
    rng = torch.hypot(predator_x[..., 0], predator_x[..., 1]) * float(dist_scale)
    return ((rng < float(radius)) & predator_mask).flatten(1).any(dim=1)


def window_attack_frames(x: torch.Tensor, mask: torch.Tensor, role: str, n_predators: int,
                         radius: float, dist_scale: float) -> torch.Tensor:
    """Attack frames ``[B, T, A]`` from a role's neighbour rows ``x [B, T, A, N, F]`` (the
    neighbours' ``dx, dy`` in arena diagonals) and ``mask [B, T, A, N]``: the criterion of
    :func:`attack_transitions` read from the focal agent's own rows. Prey: the predator row
    (row 0, channels 1-2 after the predator flag) present and closer than ``radius``.
    Predator: any present row closer."""
    if not float(radius) > 0:
        raise ValueError(f"trainer.stratify.radius must be > 0, got {radius}")
    if n_predators != 1:
        raise ValueError("trainer.stratify.critic_share / bc_share need a predator-prey expert "
                         f"with one predator (this one has {n_predators})")
    if role == "prey":
        rng = torch.hypot(x[..., 0, 1], x[..., 0, 2]) * float(dist_scale)   # [B, T, A]
        return (rng < float(radius)) & mask[..., 0]
    if role == "predator":
        rng = torch.hypot(x[..., 0], x[..., 1]) * float(dist_scale)         # [B, T, A, N]
        return ((rng < float(radius)) & mask).any(-1)
    raise ValueError(f"role must be 'predator' or 'prey', got {role!r}")


def window_attack_transitions(w, role: str, n_predators: int, radius: float,
                              dist_scale: float) -> torch.Tensor:
    """Attack transitions ``[B, T-1, A]`` of a role's windows ``w`` (:class:`Windows`): those
    whose first frame is an attack frame (:func:`window_attack_frames`), the focal agent
    present at both frames."""
    hit = window_attack_frames(w.x[:, :-1], w.mask[:, :-1], role, n_predators, radius, dist_scale)
    return hit & w.agent_mask[:, :-1] & w.agent_mask[:, 1:]


def attack_split(ds, radius: float, split: str = "train") -> tuple[torch.Tensor, torch.Tensor]:
    """Window indices of ``split`` of an :class:`~ppgail.data.tensors.ExpertDataset`:
    ``(attack, rest)``."""
    if split not in ds.split:
        raise KeyError(f"unknown split {split!r}; the dataset has {sorted(ds.split)}")
    idx = ds.split[split]
    hit = attack_mask(ds.pos[idx], ds.present[idx], ds.n_predators, radius).to(idx.device)
    return idx[hit], idx[~hit]


class StratifiedSampler:
    """Draws ``round(n * share)`` windows from ``attack`` and the rest from ``rest``."""

    def __init__(self, attack: torch.Tensor, rest: torch.Tensor, share: float, strict: bool = True):
        share = float(share)
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"trainer.stratify.attack_share must be in [0, 1], got {share}")
        if not strict and attack.numel() == 0:
            share = 0.0  # policy windows without an attack: all from the rest
        elif not strict and rest.numel() == 0:
            share = 1.0
        if attack.numel() == 0 and rest.numel() == 0:
            raise ValueError("StratifiedSampler needs at least one window")
        if share > 0 and attack.numel() == 0:
            raise ValueError(f"trainer.stratify.attack_share={share} but no window is an attack "
                             "window: raise trainer.stratify.radius or set attack_share: null")
        if share < 1 and rest.numel() == 0:
            raise ValueError(f"trainer.stratify.attack_share={share} < 1 but every window is an "
                             "attack window: lower trainer.stratify.radius or set attack_share: 1")
        self.attack, self.rest, self.share = attack, rest, share

    @property
    def observed_share(self) -> float:
        """Share of attack windows in the split (what uniform sampling would give)."""
        n = self.attack.numel() + self.rest.numel()
        return self.attack.numel() / max(n, 1)

    def sample(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` window indices (on the index device), ``round(n * share)`` of them attacks."""
        n = int(n)
        k = int(round(n * self.share))
        dev = generator.device if generator is not None else self.attack.device
        parts = []
        for pool, m in ((self.attack, k), (self.rest, n - k)):
            if m:
                pick = torch.randint(pool.numel(), (m,), generator=generator, device=dev)
                parts.append(pool.to(dev)[pick])
        out = torch.cat(parts) if parts else torch.zeros(0, dtype=torch.long, device=dev)
        out = out[torch.randperm(n, generator=generator, device=dev)]
        return out.to(self.attack.device)

    @classmethod
    def from_mask(cls, attack: torch.Tensor, share: float, strict: bool = True) -> StratifiedSampler:
        """From a ``[B]`` bool attack mask of a batch of windows (e.g. :func:`window_attack_mask`)."""
        idx = torch.arange(attack.numel(), device=attack.device)
        return cls(idx[attack], idx[~attack], share, strict)

    @classmethod
    def from_dataset(cls, ds, share: float, radius: float, split: str = "train") -> StratifiedSampler:
        return cls(*attack_split(ds, radius, split), share)


def sampler_from_cfg(ds, node, split: str = "train") -> StratifiedSampler | None:
    """From ``trainer.stratify`` (``attack_share``, ``radius``); None when the share is null."""
    if node is None or node.get("attack_share") is None:
        return None
    return StratifiedSampler.from_dataset(ds, float(node["attack_share"]),
                                          float(node.get("radius", 8.0)), split)
