"""The batched 2-D arena that policies act in (thesis §4.4).

Every tensor may carry any leading batch dimensions (population, worlds, ...); agents are the
last (positions: second to last) dimension, agent 0 being the predator when there is one.

Kinematics (shared with the Couzin experts, so that an expert track and an arena replay of
its actions agree)::

    heading_{t+1} = wrap(heading_t + turn_t),   turn_t = (2 a_t - 1) * max_turn
    pos_{t+1}     = pos_t + speed_role * step_size * (cos, sin)(heading_{t+1})
    walls         : clamp the position into [0, W] x [0, H] and reflect the heading
                    (boundary="reflect", the thesis); "periodic" wraps; "none" is unbounded

Velocity in the arena is ``speed_role * (cos, sin)(heading)``; observations are
:func:`ppgail.data.features.scene_features` of the state (the one feature implementation).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from ppgail.data.features import (
    arena_dist_scale,
    scene_features,
    turn_from_action,
    wrap_angle,
)

BOUNDARIES = ("reflect", "periodic", "none")


@dataclass
class ArenaState:
    """State of a batch of scenes: ``pos [..., A, 2]``, ``heading [..., A]`` (radians),
    ``present [..., A]`` bool (absent agents are frozen and masked out of observations)."""

    pos: torch.Tensor
    heading: torch.Tensor
    present: torch.Tensor

    def __post_init__(self):
        if self.pos.shape[-1:] != (2,) or self.heading.shape != self.pos.shape[:-1]:
            raise ValueError(
                f"ArenaState expects pos [..., A, 2] and heading [..., A]; got "
                f"{tuple(self.pos.shape)} and {tuple(self.heading.shape)}"
            )
        if self.present.shape != self.heading.shape or self.present.dtype != torch.bool:
            raise ValueError(
                f"ArenaState.present must be a bool tensor of shape {tuple(self.heading.shape)}, "
                f"got {self.present.dtype} {tuple(self.present.shape)}"
            )

    @classmethod
    def from_positions(
        cls,
        pos: torch.Tensor,
        heading: torch.Tensor,
        present: torch.Tensor | None = None,
    ) -> ArenaState:
        """A state from given positions ``[..., A, 2]`` and headings ``[..., A]`` (e.g. frame 0
        of expert windows); ``present`` defaults to all True."""
        pos = torch.as_tensor(pos, dtype=torch.float32)
        heading = torch.as_tensor(heading, dtype=torch.float32, device=pos.device)
        if present is None:
            present = torch.ones(heading.shape, dtype=torch.bool, device=pos.device)
        else:
            present = torch.as_tensor(present, device=pos.device).bool()
        return cls(pos=pos, heading=wrap_angle(heading), present=present)

    @property
    def batch_shape(self) -> torch.Size:
        return self.heading.shape[:-1]

    @property
    def n_agents(self) -> int:
        return self.heading.shape[-1]

    @property
    def device(self) -> torch.device:
        return self.pos.device

    def to(self, device) -> ArenaState:
        return ArenaState(self.pos.to(device), self.heading.to(device), self.present.to(device))

    def clone(self) -> ArenaState:
        return ArenaState(self.pos.clone(), self.heading.clone(), self.present.clone())


def square_state(
    batch_shape: Sequence[int],
    n_agents: int,
    center: tuple[float, float],
    side: float,
    generator: torch.Generator | None = None,
    device=None,
) -> ArenaState:
    """Uniform positions in a square of side ``side`` around ``center`` and uniform random
    headings in [-pi, pi) (the Couzin 2002 start; also the simulate stage's)."""
    if side <= 0:
        raise ValueError(f"init_side must be > 0, got {side}")
    g_dev = generator.device if generator is not None else torch.device("cpu")
    device = torch.device(device) if device is not None else g_dev
    shape = (*batch_shape, n_agents)
    # drawn on the generator's device: a CPU generator gives the same start on any device
    u = torch.rand((*shape, 2), generator=generator, device=g_dev).to(device)
    c = torch.tensor(center, dtype=torch.float32, device=device)
    pos = c + (u - 0.5) * side
    heading = (torch.rand(shape, generator=generator, device=g_dev).to(device) * 2 - 1) * math.pi
    return ArenaState.from_positions(pos, heading)


def apply_boundary(
    pos: torch.Tensor, heading: torch.Tensor, width: float, height: float, boundary: str
) -> tuple[torch.Tensor, torch.Tensor]:
    """Walls: ``reflect`` clamps into [0, W] x [0, H] and mirrors the heading component that
    left the arena; ``periodic`` wraps the position; ``none`` leaves both alone."""
    if boundary == "none":
        return pos, heading
    if boundary == "periodic":
        size = torch.tensor([width, height], dtype=pos.dtype, device=pos.device)
        return torch.remainder(pos, size), heading
    x, y = pos[..., 0], pos[..., 1]
    out_x = (x < 0) | (x > width)
    out_y = (y < 0) | (y > height)
    heading = torch.where(out_x, math.pi - heading, heading)
    heading = torch.where(out_y, -heading, heading)
    pos = torch.stack([x.clamp(0.0, width), y.clamp(0.0, height)], dim=-1)
    return pos, wrap_angle(heading)


def advance(
    state: ArenaState,
    turn: torch.Tensor,
    speed: torch.Tensor,
    step_size: float,
    width: float,
    height: float,
    boundary: str,
) -> ArenaState:
    """One kinematic step (module docstring); ``turn [..., A]`` radians, ``speed [A]``.

    Absent agents keep their state. Used by :class:`Arena` and by the Couzin experts.
    """
    heading = wrap_angle(state.heading + turn)
    step = (speed * step_size)[..., None]
    pos = state.pos + step * torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)
    pos, heading = apply_boundary(pos, heading, width, height, boundary)
    keep = state.present
    return ArenaState(
        pos=torch.where(keep[..., None], pos, state.pos),
        heading=torch.where(keep, heading, state.heading),
        present=state.present,
    )


def check_positive(name: str, value: float) -> float:
    """``value`` as float, or a ValueError naming the field ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number > 0, got {value!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def check_boundary(name: str, value: str) -> str:
    if value not in BOUNDARIES:
        raise ValueError(f"{name} must be one of {list(BOUNDARIES)}, got {value!r}")
    return value


class Arena:
    """W worlds x A agents, constant speed per role, action in [0, 1] -> turn in
    [-max_turn, max_turn] (thesis §4.4). Deterministic: ``step`` draws no randomness."""

    def __init__(
        self,
        width: float,
        height: float,
        n_prey: int,
        n_predators: int,
        prey_speed: float,
        pred_speed: float,
        step_size: float,
        max_turn: float,
        max_speed: float,
        boundary: str = "reflect",
        device="cpu",
        _prefix: str = "",
    ):
        p = _prefix
        self.width = check_positive(f"{p}width", width)
        self.height = check_positive(f"{p}height", height)
        self.prey_speed = check_positive(f"{p}prey_speed", prey_speed)
        self.pred_speed = check_positive(f"{p}pred_speed", pred_speed)
        self.step_size = check_positive(f"{p}step_size", step_size)
        self.max_turn = check_positive(f"{p}max_turn", max_turn)
        self.max_speed = check_positive(f"{p}max_speed", max_speed)
        self.boundary = check_boundary(f"{p}boundary", boundary)
        if int(n_predators) not in (0, 1):
            raise ValueError(f"n_predators must be 0 or 1, got {n_predators}")
        need = 1 if n_predators else 2
        if int(n_prey) < need:
            raise ValueError(f"n_prey must be >= {need} with {n_predators} predator(s), got {n_prey}")
        self.n_prey, self.n_predators = int(n_prey), int(n_predators)
        self.n_agents = self.n_prey + self.n_predators
        self.device = torch.device(device)
        self.dist_scale = arena_dist_scale(self.width, self.height)
        speed = torch.full((self.n_agents,), self.prey_speed, device=self.device)
        if self.n_predators:
            speed[0] = self.pred_speed
        self.speed = speed

    @classmethod
    def from_cfg(cls, env_cfg, n_prey: int, n_predators: int, device="cpu") -> Arena:
        """Build from the ``env`` config group (errors name ``env.<field>``)."""
        keys = ("width", "height", "prey_speed", "pred_speed", "step_size", "max_turn", "max_speed")
        missing = [k for k in keys if k not in env_cfg]
        if missing:
            raise ValueError(f"env config lacks {missing}; expected the keys of conf/env/couzin.yaml")
        return cls(
            **{k: env_cfg[k] for k in keys},
            boundary=env_cfg.get("boundary", "reflect"),
            n_prey=n_prey,
            n_predators=n_predators,
            device=device,
            _prefix="env.",
        )

    @property
    def center(self) -> tuple[float, float]:
        return (self.width / 2, self.height / 2)

    def _check(self, state: ArenaState) -> None:
        if state.n_agents != self.n_agents:
            raise ValueError(
                f"state has {state.n_agents} agents, the arena {self.n_agents} "
                f"({self.n_predators} predator(s) + {self.n_prey} prey)"
            )

    def step(self, state: ArenaState, action: torch.Tensor) -> ArenaState:
        """Apply ``action [..., A]`` in [0, 1] (clipped) and move every present agent."""
        self._check(state)
        if action.shape != state.heading.shape:
            raise ValueError(
                f"action must have shape {tuple(state.heading.shape)} (one per agent), "
                f"got {tuple(action.shape)}"
            )
        turn = turn_from_action(action.clamp(0.0, 1.0), self.max_turn)
        return advance(
            state, turn, self.speed, self.step_size, self.width, self.height, self.boundary
        )

    def velocity(self, state: ArenaState) -> torch.Tensor:
        """``speed_role * (cos, sin)(heading)``, ``[..., A, 2]``."""
        u = torch.stack([torch.cos(state.heading), torch.sin(state.heading)], dim=-1)
        return self.speed[:, None] * u

    def observe(self, state: ArenaState):
        """Per-role features of every agent (``scene_features``, eq. 2-5)."""
        self._check(state)
        return scene_features(
            state.pos,
            self.velocity(state),
            state.heading,
            state.present,
            self.n_predators,
            dist_scale=self.dist_scale,
            max_speed=self.max_speed,
        )

    def random_state(
        self, batch_shape: Sequence[int], side: float, generator: torch.Generator | None = None
    ) -> ArenaState:
        """Agents uniform in a square of side ``side`` around the centre, random headings."""
        return square_state(batch_shape, self.n_agents, self.center, side, generator, self.device)


@dataclass
class Rollout:
    """Stacked trajectory: ``pos [..., S+1, A, 2]``, ``heading [..., S+1, A]``,
    ``present [..., S+1, A]``, ``turn [..., S, A]`` (radians, heading_{t+1} - heading_t before
    walls), ``action [..., S, A]`` in [0, 1] (None for experts that do not act through an arena)."""

    pos: torch.Tensor
    heading: torch.Tensor
    present: torch.Tensor
    turn: torch.Tensor
    action: torch.Tensor | None = None

    @staticmethod
    def stack(states: list[ArenaState], turns: list[torch.Tensor], actions=None) -> Rollout:
        t_pos = states[0].pos.dim() - 2  # time axis goes before the agent axis
        return Rollout(
            pos=torch.stack([s.pos for s in states], dim=t_pos),
            heading=torch.stack([s.heading for s in states], dim=t_pos),
            present=torch.stack([s.present for s in states], dim=t_pos),
            turn=torch.stack(turns, dim=t_pos) if turns else states[0].heading.new_zeros(
                (*states[0].batch_shape, 0, states[0].n_agents)
            ),
            action=torch.stack(actions, dim=t_pos) if actions else None,
        )


def rollout(
    arena: Arena,
    state: ArenaState,
    policy_fn: Callable[[ArenaState, dict], torch.Tensor],
    steps: int,
) -> Rollout:
    """Run ``policy_fn(state, obs) -> action [..., A]`` for ``steps`` steps from ``state``."""
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    states, turns, actions = [state], [], []
    for _ in range(steps):
        a = policy_fn(state, arena.observe(state))
        nxt = arena.step(state, a)
        actions.append(a.clamp(0.0, 1.0))
        turns.append(turn_from_action(actions[-1], arena.max_turn))
        state = nxt
        states.append(state)
    return Rollout.stack(states, turns, actions)
