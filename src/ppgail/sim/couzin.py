"""The Couzin et al. (2002) zonal model in 2-D, vectorised in torch over worlds and agents.

Social rules of a prey ``i`` (Couzin et al. 2002, "Collective memory and spatial sorting in
animal groups", eqs. 1-3), computed from the neighbours it perceives (all but a rear blind
sector of ``blind_angle_deg``):

* zone of repulsion ``|r_ij| < r_r``:  ``d_r = -sum_j r_ij/|r_ij|``; when it is not empty it
  overrides everything else;
* zone of orientation ``r_r <= |r_ij| < r_o``:  ``d_o = sum_j v_j`` (the focal included);
* zone of attraction ``r_o <= |r_ij| < r_a``:  ``d_a = sum_j r_ij/|r_ij|``;
* only one of (o, a) occupied -> that direction; both -> ``(d_o/|d_o| + d_a/|d_a|)/2``;
  none -> keep going. (``r_o = r_r + Δr_o``, ``r_a = r_o + Δr_a``.)

The desired heading is rotated by Gaussian noise (``noise_std`` rad), then the agent turns
towards it by at most ``turn_rate`` rad per step (``θτ``), and moves at constant speed by
:func:`ppgail.sim.arena.advance` -- the arena's own kinematics and walls.

Predator-prey variant (thesis §5.2 expert): agent 0 is the predator. A prey whose distance to
the predator is below ``threat_radius`` turns directly away from it, with priority over the
social rules (the predator is never a social neighbour). The predator heads for the nearest
prey inside ``chase_radius`` within its field of view ``fov_deg``, else for the prey's centre
of mass; it has its own speed (``env.pred_speed``), turn rate and noise.

Units: ``turn_rate`` and ``noise_std`` are per step; speeds per unit time and ``step_size``
the time per step (Couzin 2002: speed 3, τ = 0.1 s, θ = 40°/s -> 4° per step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ppgail.data.features import wrap_angle
from ppgail.sim.arena import (
    ArenaState,
    Rollout,
    advance,
    check_boundary,
    check_positive,
    square_state,
)


@dataclass(frozen=True)
class PredatorParams:
    """The predator of the predator-prey variant (``expert.predator`` config node)."""

    threat_radius: float = 8.0
    chase_radius: float = 15.0
    fov_deg: float = 270.0
    turn_rate: float = 0.25
    noise_std: float = 0.05
    init_distance: float = 20.0  # start at this distance from the arena centre, random bearing


class CouzinModel:
    """Zonal model for ``n_predators`` (0 or 1) + ``n_prey`` agents; see the module docstring."""

    def __init__(
        self,
        n_prey: int,
        n_predators: int = 0,
        *,
        r_repulsion: float = 1.0,
        r_orientation: float = 4.0,
        r_attraction: float = 15.0,
        blind_angle_deg: float = 90.0,
        noise_std: float = 0.05,
        turn_rate: float = 0.25,
        prey_speed: float = 5.0,
        pred_speed: float = 5.0,
        step_size: float = 0.5,
        width: float = 50.0,
        height: float = 50.0,
        boundary: str = "reflect",
        predator: PredatorParams | None = None,
        device="cpu",
        _prefix: str = "",
    ):
        p = _prefix
        self.r_r = check_positive(f"{p}r_repulsion", r_repulsion)
        self.r_o = float(r_orientation)
        self.r_a = float(r_attraction)
        if not self.r_r <= self.r_o <= self.r_a:
            raise ValueError(
                f"{p}r_repulsion <= {p}r_orientation <= {p}r_attraction is required (outer radii "
                f"of the zones), got {r_repulsion}, {r_orientation}, {r_attraction}"
            )
        if not 0.0 <= float(blind_angle_deg) < 360.0:
            raise ValueError(f"{p}blind_angle_deg must be in [0, 360), got {blind_angle_deg}")
        if float(noise_std) < 0:
            raise ValueError(f"{p}noise_std must be >= 0, got {noise_std}")
        self.blind_angle_deg = float(blind_angle_deg)
        self.noise_std = float(noise_std)
        self.turn_rate = check_positive(f"{p}turn_rate", turn_rate)
        self.prey_speed = check_positive("env.prey_speed" if p else "prey_speed", prey_speed)
        self.pred_speed = check_positive("env.pred_speed" if p else "pred_speed", pred_speed)
        self.step_size = check_positive("env.step_size" if p else "step_size", step_size)
        self.width = check_positive("env.width" if p else "width", width)
        self.height = check_positive("env.height" if p else "height", height)
        self.boundary = check_boundary(f"{p}boundary", boundary)
        if int(n_predators) not in (0, 1):
            raise ValueError(f"n_predators must be 0 or 1, got {n_predators}")
        if int(n_predators) and predator is None:
            raise ValueError("n_predators=1 needs predator parameters (expert.predator)")
        if int(n_prey) < 1:
            raise ValueError(f"n_prey must be >= 1, got {n_prey}")
        self.n_prey, self.n_predators = int(n_prey), int(n_predators)
        self.n_agents = self.n_prey + self.n_predators
        self.predator = predator if self.n_predators else None
        if self.predator is not None:
            q = f"{p.replace('couzin.', '')}predator."
            check_positive(f"{q}threat_radius", self.predator.threat_radius)
            check_positive(f"{q}chase_radius", self.predator.chase_radius)
            check_positive(f"{q}turn_rate", self.predator.turn_rate)
            if not 0.0 < self.predator.fov_deg <= 360.0:
                raise ValueError(f"{q}fov_deg must be in (0, 360], got {self.predator.fov_deg}")
        self.device = torch.device(device)
        dev = self.device
        is_pred = torch.zeros(self.n_agents, dtype=torch.bool, device=dev)
        is_pred[: self.n_predators] = True
        self.is_pred = is_pred
        speed = torch.full((self.n_agents,), self.prey_speed, device=dev)
        turn = torch.full((self.n_agents,), self.turn_rate, device=dev)
        noise = torch.full((self.n_agents,), self.noise_std, device=dev)
        # cos of the half field of view: j is perceived by i if cos(angle(v_i, r_ij)) >= this
        half_fov = torch.full(
            (self.n_agents,), math.radians(180.0 - self.blind_angle_deg / 2), device=dev
        )
        if self.predator is not None:
            speed[0] = self.pred_speed
            turn[0] = self.predator.turn_rate
            noise[0] = self.predator.noise_std
            half_fov[0] = math.radians(self.predator.fov_deg / 2)
        self.speed, self.turn, self.noise = speed, turn, noise
        # a full circle is seen whatever rounding does to cos(pi)
        self.cos_half_fov = torch.where(
            half_fov >= math.pi - 1e-9, torch.full_like(half_fov, -2.0), torch.cos(half_fov)
        )
        self.eye = torch.eye(self.n_agents, dtype=torch.bool, device=dev)

    @classmethod
    def from_cfg(cls, expert_cfg, env_cfg, device="cpu") -> CouzinModel:
        """From the ``expert`` (``couzin``, ``predator`` nodes) and ``env`` config groups."""
        c = expert_cfg.couzin
        pred = None
        if int(expert_cfg.n_predators):
            if expert_cfg.get("predator") is None:
                raise ValueError("expert.n_predators=1 needs an expert.predator config node")
            pc = expert_cfg.predator
            pred = PredatorParams(
                threat_radius=float(pc.threat_radius),
                chase_radius=float(pc.chase_radius),
                fov_deg=float(pc.fov_deg),
                turn_rate=float(pc.turn_rate),
                noise_std=float(pc.get("noise_std", c.noise_std)),
                init_distance=float(pc.get("init_distance", 20.0)),
            )
        return cls(
            n_prey=int(expert_cfg.n_prey),
            n_predators=int(expert_cfg.n_predators),
            r_repulsion=c.r_repulsion,
            r_orientation=c.r_orientation,
            r_attraction=c.r_attraction,
            blind_angle_deg=c.blind_angle_deg,
            noise_std=c.noise_std,
            turn_rate=c.turn_rate,
            prey_speed=env_cfg.prey_speed,
            pred_speed=env_cfg.pred_speed,
            step_size=env_cfg.step_size,
            width=env_cfg.width,
            height=env_cfg.height,
            boundary=c.get("boundary", env_cfg.get("boundary", "reflect")),
            predator=pred,
            device=device,
            _prefix="expert.couzin.",
        )

    # ------------------------------------------------------------------ initial states
    def initial_state(
        self,
        batch_shape,
        side: float,
        generator: torch.Generator | None = None,
        center: tuple[float, float] | None = None,
    ) -> ArenaState:
        """Prey uniform in a square of side ``side`` around ``center`` (default: the arena
        centre), random headings; the predator at ``predator.init_distance`` from the centre
        at a random bearing, heading to the centre. Inside the arena unless boundary=none."""
        center = center or (self.width / 2, self.height / 2)
        st = square_state(batch_shape, self.n_agents, center, side, generator, self.device)
        if self.predator is None:
            return st
        g_dev = generator.device if generator is not None else torch.device("cpu")
        u = torch.rand(tuple(batch_shape), generator=generator, device=g_dev).to(self.device)
        bearing = (u * 2 - 1) * math.pi
        r = self.predator.init_distance
        c = torch.tensor(center, dtype=torch.float32, device=self.device)
        p0 = c + r * torch.stack([torch.cos(bearing), torch.sin(bearing)], dim=-1)
        if self.boundary != "none":
            p0 = torch.stack([p0[..., 0].clamp(0, self.width), p0[..., 1].clamp(0, self.height)], -1)
        pos, heading = st.pos.clone(), st.heading.clone()
        pos[..., 0, :] = p0
        heading[..., 0] = wrap_angle(bearing + math.pi)
        return ArenaState(pos, heading, st.present)

    # ------------------------------------------------------------------ dynamics
    def _offsets(self, pos: torch.Tensor) -> torch.Tensor:
        """``r_ij = pos_j - pos_i`` ``[..., A, A, 2]`` (minimum image when periodic)."""
        d = pos[..., None, :, :] - pos[..., :, None, :]
        if self.boundary == "periodic":
            size = torch.tensor([self.width, self.height], dtype=pos.dtype, device=pos.device)
            d = d - size * torch.round(d / size)
        return d

    def desired_direction(self, state: ArenaState) -> torch.Tensor:
        """Desired direction vectors ``[..., A, 2]`` before noise (zero vector = keep heading)."""
        pos, heading, present = state.pos, state.heading, state.present
        u = torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)  # [..., A, 2]
        d = self._offsets(pos)
        dist = torch.linalg.vector_norm(d, dim=-1)  # [..., A, A]
        rhat = d / dist.clamp_min(1e-9)[..., None]
        cos_to = (u[..., :, None, :] * rhat).sum(-1)
        seen = cos_to >= self.cos_half_fov[:, None]
        valid = present[..., :, None] & present[..., None, :] & ~self.eye
        prey_pair = ~self.is_pred[:, None] & ~self.is_pred[None, :]
        social = valid & seen & prey_pair
        zr = social & (dist < self.r_r)
        zo = social & (dist >= self.r_r) & (dist < self.r_o)
        za = social & (dist >= self.r_o) & (dist < self.r_a)
        f = rhat.dtype
        d_r = -(zr[..., None].to(f) * rhat).sum(-2)
        n_o = zo.sum(-1)
        d_o = torch.einsum("...ij,...jk->...ik", zo.to(f), u) + u * (n_o > 0)[..., None]
        d_a = (za[..., None].to(f) * rhat).sum(-2)
        d_o_hat = d_o / torch.linalg.vector_norm(d_o, dim=-1, keepdim=True).clamp_min(1e-9)
        d_a_hat = d_a / torch.linalg.vector_norm(d_a, dim=-1, keepdim=True).clamp_min(1e-9)
        has_o = (n_o > 0)[..., None]
        has_a = za.any(-1)[..., None]
        has_r = zr.any(-1)[..., None]
        oa = torch.where(
            has_o & has_a,
            0.5 * (d_o_hat + d_a_hat),
            torch.where(has_o, d_o_hat, torch.where(has_a, d_a_hat, torch.zeros_like(u))),
        )
        desired = torch.where(has_r, d_r, oa)
        if self.predator is None:
            return desired
        # prey under threat flee straight away from the predator (agent 0)
        to_pred = d[..., self.n_predators :, 0, :]  # pos_pred - pos_i, [..., n_prey, 2]
        dist_pred = dist[..., self.n_predators :, 0]
        threat = (
            (dist_pred < self.predator.threat_radius)
            & present[..., :1]
            & present[..., self.n_predators :]
        )
        flee = -to_pred / dist_pred.clamp_min(1e-9)[..., None]
        prey_desired = torch.where(threat[..., None], flee, desired[..., self.n_predators :, :])
        # predator: nearest perceived prey within the chase radius, else the prey's centre
        cand = valid[..., 0, 1:] & seen[..., 0, 1:] & (dist[..., 0, 1:] < self.predator.chase_radius)
        dmask = torch.where(cand, dist[..., 0, 1:], torch.full_like(dist[..., 0, 1:], math.inf))
        nearest = dmask.argmin(-1, keepdim=True)  # [..., 1]
        to_nearest = torch.gather(rhat[..., 0, 1:, :], -2, nearest[..., None].expand(*nearest.shape, 2))[
            ..., 0, :
        ]
        prey_present = present[..., 1:].to(f)
        n_p = prey_present.sum(-1, keepdim=True).clamp_min(1.0)
        to_centre = (d[..., 0, 1:, :] * prey_present[..., None]).sum(-2) / n_p
        pred_desired = torch.where(cand.any(-1, keepdim=True), to_nearest, to_centre)
        return torch.cat([pred_desired[..., None, :], prey_desired], dim=-2)

    def turn_towards(
        self, state: ArenaState, desired: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Heading change ``[..., A]``: desired angle + N(0, noise_std), limited to the turn rate.

        A zero desired vector means "keep the heading" (noise still applies)."""
        heading = state.heading
        norm = torch.linalg.vector_norm(desired, dim=-1)
        target = torch.where(norm > 1e-9, torch.atan2(desired[..., 1], desired[..., 0]), heading)
        if self.noise_std > 0 or bool((self.noise > 0).any()):
            g_dev = generator.device if generator is not None else heading.device
            eps = torch.randn(heading.shape, generator=generator, device=g_dev).to(heading.device)
            target = target + self.noise * eps
        delta = wrap_angle(target - heading)
        return torch.maximum(torch.minimum(delta, self.turn), -self.turn)

    def step(
        self, state: ArenaState, generator: torch.Generator | None = None
    ) -> tuple[ArenaState, torch.Tensor]:
        """One synchronous update of every agent; returns ``(next_state, turn [..., A])``."""
        turn = self.turn_towards(state, self.desired_direction(state), generator)
        nxt = advance(state, turn, self.speed, self.step_size, self.width, self.height, self.boundary)
        return nxt, torch.where(state.present, turn, torch.zeros_like(turn))

    def simulate(
        self,
        state: ArenaState,
        steps: int,
        generator: torch.Generator | None = None,
        progress: bool = False,
        record_every: int = 1,
    ) -> Rollout:
        """Run ``steps`` steps; stack every ``record_every``-th state (turns of recorded steps)."""
        if steps < 0:
            raise ValueError(f"steps must be >= 0, got {steps}")
        it = range(steps)
        if progress:
            from tqdm.auto import tqdm

            it = tqdm(it, desc="couzin", unit="step", leave=False)
        states, turns = [state], []
        for t in it:
            state, turn = self.step(state, generator)
            if (t + 1) % record_every == 0:
                states.append(state)
                turns.append(turn)
        return Rollout.stack(states, turns)
