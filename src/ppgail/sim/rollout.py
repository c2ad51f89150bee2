"""The one rollout implementation: policies acting in the batched arena (thesis §4.4,
DESIGN "Performance stance"). Training, evaluation and analysis all call it.

Every perturbation x episode of a generation runs in ONE arena rollout: states carry a
leading population axis ``P`` (one member per ES candidate) and an episode axis ``E`` (the
expert window initial states, shared by every member, so the mirrored pair ``theta +/- sigma
eps`` starts from the same states, §4.4), i.e. ``pos [P, E, A, 2]``. Both roles act every
step through ``ModularPolicy.population_forward`` with per-member flat parameters (``None``
= the module's own parameters broadcast over ``P``). Observations come from
``arena.observe`` (``ppgail.data.features.scene_features``, the expert's feature code).

Every consumer runs the same step loop (:func:`run_steps`: observe, act, step):

* :func:`collect` keeps the whole trajectory of one policy (``P = 1``; the EMA policies of
  Algorithm 1 line 5) and cuts it into windows of length ``T`` with the expert's stride, for
  the critic updates and the distribution metrics;
* :func:`evaluate_population` streams the perturbed rollouts: every ``T`` generated frames
  form one (non-overlapping) window per member and episode, handed to ``score_fn`` at once,
  so memory stays at ``T`` frames whatever the rollout length;
* :func:`policy_rollout` returns the raw states of one policy set as a
  :class:`ppgail.sim.arena.Rollout` (evaluation and analysis).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import torch

from ppgail.data.features import turn_from_action
from ppgail.sim.arena import Arena, ArenaState, Rollout

ROLES = ("predator", "prey")


@dataclass
class Windows:
    """Windows of one role in the expert's layout: ``x [B, T, A_r, N_r, F]`` (state channels),
    ``mask [B, T, A_r, N_r]``, ``agent_mask [B, T, A_r]``."""

    x: torch.Tensor
    mask: torch.Tensor
    agent_mask: torch.Tensor

    def __len__(self) -> int:
        return self.x.shape[0]

    def index(self, idx: torch.Tensor) -> Windows:
        return Windows(self.x[idx], self.mask[idx], self.agent_mask[idx])


@dataclass
class Collected:
    """A collected rollout: per-role :class:`Windows` plus the raw states
    ``pos [E, S+1, A, 2]``, ``heading [E, S+1, A]``, ``present [E, S+1, A]``."""

    windows: dict[str, Windows]
    pos: torch.Tensor
    heading: torch.Tensor
    present: torch.Tensor


def roles_of(n_predators: int) -> tuple[str, ...]:
    return ROLES if n_predators else ("prey",)


def initial_state(ds, idx: torch.Tensor, device) -> ArenaState:
    """Frame 0 of the expert windows ``idx`` as arena states ``[E, A]`` (§4.4: rollouts start
    from the expert buffer)."""
    idx = idx.to(ds.pos.device)
    return ArenaState(
        pos=ds.pos[idx, 0].to(device).float(),
        heading=ds.heading[idx, 0].to(device).float(),
        present=ds.present[idx, 0].to(device).bool(),
    )


def broadcast(state: ArenaState, p: int) -> ArenaState:
    """``[E, A]`` states repeated over a leading population axis ``[P, E, A]``."""
    return ArenaState(
        state.pos.unsqueeze(0).expand(p, *state.pos.shape).contiguous(),
        state.heading.unsqueeze(0).expand(p, *state.heading.shape).contiguous(),
        state.present.unsqueeze(0).expand(p, *state.present.shape).contiguous(),
    )


def act(
    arena: Arena,
    state: ArenaState,
    policies: dict,
    params: dict | None,
    generator: torch.Generator | None = None,
    deterministic: bool = False,
    shared_noise: bool = False,
    obs: dict | None = None,
) -> tuple[torch.Tensor, dict]:
    """One decision of every agent of ``state [P, E, A]``: returns ``action [P, E, A]`` and
    the observations (``{role: RoleFeatures}``; pass ``obs`` when they are known). ``shared_noise``: every population member
    draws the same standard-normal action noise (common random numbers: the candidates of a
    generation then differ only by their parameters, which lowers the ES variance)."""
    obs = arena.observe(state) if obs is None else obs
    acts = []
    for role in roles_of(arena.n_predators):
        pin, an = (params or {}).get(role, (None, None))
        f = obs[role]
        noise = None
        if shared_noise and not deterministic:
            shape = f.mask.shape
            noise = torch.randn((1, *shape[1:]), generator=generator, device=f.x.device,
                                dtype=f.x.dtype).expand(shape)
        a = policies[role].population_forward(
            pin, an, f.x, f.mask, deterministic=deterministic, generator=generator, noise=noise
        )
        acts.append(a)
    return torch.cat(acts, dim=-1), obs


def run_steps(
    arena: Arena,
    state: ArenaState,
    policies: dict,
    params: dict | None,
    steps: int,
    generator: torch.Generator | None = None,
    shared_noise: bool = False,
    deterministic: bool = False,
) -> Iterator[tuple[ArenaState, dict, torch.Tensor]]:
    """The step loop every rollout shares: from ``state [P, E, A]``, ``steps`` times act on the
    current observations, step the arena, and yield ``(new state, its observations, action)``
    (the observations are also the input of the next action). No gradients."""
    with torch.no_grad():
        obs = arena.observe(state)
    for _ in range(steps):
        with torch.no_grad():  # not held across the yield: the caller keeps its grad mode
            a, _ = act(arena, state, policies, params, generator, deterministic=deterministic,
                       shared_noise=shared_noise, obs=obs)
            state = arena.step(state, a)
            obs = arena.observe(state)
        yield state, obs, a


def collect(
    arena: Arena,
    policies: dict,
    init: ArenaState,
    steps: int,
    length: int,
    stride: int = 1,
    generator: torch.Generator | None = None,
) -> Collected:
    """Roll ``policies`` (own parameters) from ``init [E, A]`` for ``steps`` steps and cut the
    generated frames ``1..steps`` into windows of ``length`` frames every ``stride`` frames."""
    if steps < length:
        raise ValueError(
            f"train.init_steps={steps} is shorter than one window (windows.length={length}); "
            "raise train.init_steps"
        )
    state = broadcast(init, 1)
    roles = roles_of(arena.n_predators)
    feats = {r: ([], [], []) for r in roles}
    pos, heading, present = [state.pos[0]], [state.heading[0]], [state.present[0]]
    for state, obs, _ in run_steps(arena, state, policies, None, steps, generator):  # noqa: B020
        for r in roles:
            feats[r][0].append(obs[r].x[0])
            feats[r][1].append(obs[r].mask[0])
            feats[r][2].append(obs[r].agent_mask[0])
        pos.append(state.pos[0])
        heading.append(state.heading[0])
        present.append(state.present[0])
    starts = torch.arange(0, steps - length + 1, stride, device=init.pos.device)
    offs = starts[:, None] + torch.arange(length, device=init.pos.device)  # [W, T]
    windows = {}
    for r in roles:
        x, m, am = (torch.stack(v, dim=1) for v in feats[r])  # [E, S, ...]
        windows[r] = Windows(
            x[:, offs].flatten(0, 1), m[:, offs].flatten(0, 1), am[:, offs].flatten(0, 1)
        )
    return Collected(windows, torch.stack(pos, 1), torch.stack(heading, 1), torch.stack(present, 1))


@dataclass
class PopulationResult:
    """Per-member sums of the scores of each role and their counts (``[P]`` each), and the
    positions / presence of every step ``[P, E, S+1, A, (2)]`` for shaped rewards and metrics."""

    score_sum: dict[str, torch.Tensor]
    count: dict[str, torch.Tensor]
    pos: torch.Tensor
    heading: torch.Tensor
    present: torch.Tensor

    def mean(self, role: str) -> torch.Tensor:
        return self.score_sum[role] / self.count[role].clamp_min(1.0)


ScoreFn = Callable[[dict[str, Windows], int, ArenaState],
                   dict[str, tuple[torch.Tensor, torch.Tensor]]]


def evaluate_population(
    arena: Arena,
    policies: dict,
    params: dict,
    init: ArenaState,
    steps: int,
    length: int,
    score_fn: ScoreFn,
    population: int,
    generator: torch.Generator | None = None,
    shared_noise: bool = True,
) -> PopulationResult:
    """Roll the ``population`` members (``params = {role: (pin [P, Dp] | None, an [P, Da] | None)}``)
    from the shared initial states ``init [E, A]`` for ``steps`` steps (with common action
    noise across members when ``shared_noise``). Each complete block of
    ``length`` generated frames is passed to ``score_fn(windows, P, states) -> {key: (sum [P],
    count [P])}`` as ``{role: Windows}`` with ``B = P * E`` (member-major), and ``states`` the
    same frames as an :class:`ArenaState` ``[B, T, A]``. The sums and counts of every key
    returned (a role, or e.g. ``"prey/attack"`` for a part of its transitions) are added up."""
    if steps < length:
        raise ValueError(
            f"train.pert_steps={steps} is shorter than one window (windows.length={length}); "
            "raise train.pert_steps"
        )
    p = population
    state = broadcast(init, p)
    roles = roles_of(arena.n_predators)
    dev = init.pos.device
    sums: dict[str, torch.Tensor] = {r: torch.zeros(p, device=dev) for r in roles}
    counts: dict[str, torch.Tensor] = {r: torch.zeros(p, device=dev) for r in roles}
    buf = {r: ([], [], []) for r in roles}
    pos, heading, present = [state.pos], [state.heading], [state.present]
    for state, obs, _ in run_steps(arena, state, policies, params, steps, generator, shared_noise):  # noqa: B020
        for r in roles:
            buf[r][0].append(obs[r].x)
            buf[r][1].append(obs[r].mask)
            buf[r][2].append(obs[r].agent_mask)
        pos.append(state.pos)
        heading.append(state.heading)
        present.append(state.present)
        if len(buf[roles[0]][0]) == length:
            win = {
                r: Windows(*(torch.stack(v, dim=2).flatten(0, 1) for v in buf[r]))
                for r in roles
            }
            block = ArenaState(*(torch.stack(v[-length:], dim=2).flatten(0, 1)
                                 for v in (pos, heading, present)))
            with torch.no_grad():
                for r, (s, c) in score_fn(win, p, block).items():
                    sums[r] = sums.get(r, 0) + s
                    counts[r] = counts.get(r, 0) + c
            buf = {r: ([], [], []) for r in roles}
    return PopulationResult(sums, counts, torch.stack(pos, 2), torch.stack(heading, 2), torch.stack(present, 2))


def policy_rollout(
    arena: Arena,
    policies: Mapping[str, torch.nn.Module],
    init: ArenaState,
    steps: int,
    generator: torch.Generator | None = None,
    deterministic: bool = False,
) -> Rollout:
    """Roll ``policies`` ({role: ModularPolicy}) from ``init [E, A]`` for ``steps`` steps in one
    batched arena rollout; ``pos [E, steps+1, A, 2]`` etc. (``turn``/``action`` ``[E, steps, A]``)."""
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    state = broadcast(init, 1)  # [1, E, A]: act() wants a leading population axis
    pos, heading, actions = [init.pos], [init.heading], []
    for state, _, a in run_steps(arena, state, dict(policies), None, steps, generator,  # noqa: B020
                                 deterministic=deterministic):
        pos.append(state.pos[0])
        heading.append(state.heading[0])
        actions.append(a[0].clamp(0.0, 1.0))
    t = init.pos.dim() - 2  # time axis goes before the agent axis
    action = torch.stack(actions, t) if actions else init.heading.new_zeros(
        (*init.batch_shape, 0, init.n_agents))
    return Rollout(
        pos=torch.stack(pos, t),
        heading=torch.stack(heading, t),
        present=init.present.unsqueeze(t).expand(*init.batch_shape, steps + 1, init.n_agents),
        turn=turn_from_action(action, arena.max_turn),
        action=action,
    )
