"""Rollouts where some roles follow the Couzin rule and the others their policies.

The role swap of the evaluate stage (``evaluate.role_swap``) pairs a GAIL role with a BC one.
That tells which role's training moved a chase metric away from BC, but not whether a metric
is the predator's doing at all: pursuit alignment (cos of the predator's heading and its
bearing to the nearest prey) also depends on how the school is laid out. Putting the expert's
own rule in one role's place answers that (``evaluate.expert_swap``):

* ``expert_predator_gail_prey``: the Couzin predator against the learned prey. If its pursuit
  falls below the expert's, the prey's school makes pursuit hard for any predator;
* ``gail_predator_expert_prey``: the learned predator against Couzin prey.

Each step, every agent's turn comes from one source: the Couzin model's
:meth:`~ppgail.sim.couzin.CouzinModel.turn_towards` (with its noise) for agents of the rule
roles, the policy action mapped by :func:`~ppgail.data.features.turn_from_action` for the others;
then one :func:`~ppgail.sim.arena.advance` moves everybody with the arena's speeds and walls.
The Couzin model must share the arena's kinematics (speeds, step, size, walls); an expert
config whose ``turn_rate`` is ``env.max_turn`` (the shipped ones) also shares its turn limit.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import torch

from ppgail.data.features import turn_from_action
from ppgail.sim.arena import Arena, ArenaState, Rollout, advance
from ppgail.sim.rollout import act, broadcast, roles_of


def check_kinematics(arena: Arena, model) -> None:
    """Refuse a Couzin model that moves agents differently from ``arena`` (naming the fields)."""
    a, m = arena.speed, model.speed
    bad = [] if a.shape == m.shape and torch.allclose(a.to(m.device, m.dtype), m) else ["speed"]
    for k in ("step_size", "width", "height", "boundary"):
        if getattr(arena, k) != getattr(model, k):
            bad.append(k)
    if arena.n_predators != model.n_predators or arena.n_prey != model.n_prey:
        bad.append("agents")
    if bad:
        raise ValueError(f"a mixed rollout needs the Couzin model to share the arena's "
                         f"kinematics (env.* against expert.couzin.*); they differ in {bad}")


def mixed_rollout(
    arena: Arena,
    model,
    policies: Mapping[str, torch.nn.Module],
    init: ArenaState,
    steps: int,
    rule_roles: Iterable[str],
    generator: torch.Generator | None = None,
) -> Rollout:
    """Roll ``init [E, A]`` for ``steps`` steps: agents of ``rule_roles`` turn by the Couzin
    ``model``, the others by ``policies`` (module docstring). Shapes as
    :func:`ppgail.sim.rollout.policy_rollout`; ``action`` is NaN for rule-driven agents."""
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    roles = roles_of(arena.n_predators)
    rule = tuple(rule_roles)
    unknown = [r for r in rule if r not in roles]
    missing = [r for r in roles if r not in rule and r not in policies]
    if unknown or missing or not rule or set(rule) >= set(roles):
        raise ValueError(f"mixed_rollout: rule_roles {list(rule)} must be some but not all of "
                         f"{list(roles)} (unknown: {unknown}; the Couzin model alone is "
                         f"CouzinModel.simulate), and every other role needs a policy "
                         f"(missing: {missing})")
    check_kinematics(arena, model)
    npred = arena.n_predators
    by_rule = torch.zeros(arena.n_agents, dtype=torch.bool, device=init.pos.device)
    if "predator" in rule:
        by_rule[:npred] = True
    if "prey" in rule:
        by_rule[npred:] = True
    # act() runs every role; a rule role without a policy gets the other role's module as a
    # stand-in (its output is discarded), so the policy roles draw the same noise stream
    stand_in = next(policies[q] for q in roles if q not in rule)
    full = {r: policies[r] if r in policies else stand_in for r in roles}
    state = init
    pos, heading, actions, turns = [init.pos], [init.heading], [], []
    with torch.no_grad():
        for _ in range(steps):
            a, _ = act(arena, broadcast(state, 1), full, None, generator)
            a = a[0].clamp(0.0, 1.0)
            t_rule = model.turn_towards(state, model.desired_direction(state), generator)
            turn = torch.where(by_rule, t_rule, turn_from_action(a, arena.max_turn))
            turn = torch.where(state.present, turn, torch.zeros_like(turn))
            state = advance(state, turn, arena.speed, arena.step_size, arena.width,
                            arena.height, arena.boundary)
            pos.append(state.pos)
            heading.append(state.heading)
            actions.append(torch.where(by_rule, torch.full_like(a, float("nan")), a))
            turns.append(turn)
    t = init.pos.dim() - 2
    empty = init.heading.new_zeros((*init.batch_shape, 0, init.n_agents))
    return Rollout(
        pos=torch.stack(pos, t),
        heading=torch.stack(heading, t),
        present=init.present.unsqueeze(t).expand(*init.batch_shape, steps + 1, init.n_agents),
        turn=torch.stack(turns, t) if turns else empty,
        action=torch.stack(actions, t) if actions else empty,
    )
