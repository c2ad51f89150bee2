"""The Couzin et al. (2002) zonal model: zones, blind angle, turn limit, predator-prey rules,
agreement with the arena's kinematics, and the classic states at small size."""

import math

import pytest
import torch
from omegaconf import OmegaConf

from ppgail.config import compose
from ppgail.data.features import action_from_turn, wrap_angle
from ppgail.metrics.swarm import largest_cluster, milling, polarization
from ppgail.sim.arena import Arena, ArenaState, rollout
from ppgail.sim.couzin import CouzinModel, PredatorParams


def model(n_prey=2, n_predators=0, **kw):
    args = dict(r_repulsion=1.0, r_orientation=4.0, r_attraction=15.0, blind_angle_deg=90.0,
                noise_std=0.0, turn_rate=0.25, prey_speed=5.0, pred_speed=5.0, step_size=0.5,
                width=50.0, height=50.0, boundary="reflect")
    if n_predators:
        args["predator"] = PredatorParams(threat_radius=8.0, chase_radius=15.0, fov_deg=270.0,
                                          turn_rate=0.3, noise_std=0.0)
    args.update(kw)
    return CouzinModel(n_prey, n_predators, **args)


def st(pos, heading):
    return ArenaState.from_positions(torch.tensor(pos), torch.tensor(heading))


def angle(v):
    """Angle of a 2-vector in [-pi, pi), so that pi and -pi compare equal."""
    return wrap_angle(torch.atan2(v[1], v[0])).item()


def test_zone_rules():
    m = model()
    # repulsion: 0.5 apart, facing each other -> each wants to move away from the other
    d = m.desired_direction(st([[10.0, 10.0], [10.5, 10.0]], [0.0, math.pi]))
    assert angle(d[0]) == pytest.approx(-math.pi, abs=1e-6)
    assert angle(d[1]) == pytest.approx(0.0, abs=1e-6)
    # orientation: 2 apart, headings 0 and pi/2 -> both want the mean direction pi/4
    d = m.desired_direction(st([[10.0, 10.0], [12.0, 10.0]], [0.0, math.pi / 2]))
    assert angle(d[0]) == pytest.approx(math.pi / 4, abs=1e-6)
    assert angle(d[1]) == pytest.approx(math.pi / 4, abs=1e-6)
    # attraction: 10 apart -> towards each other
    d = m.desired_direction(st([[10.0, 10.0], [10.0, 20.0]], [0.0, 0.0]))
    assert angle(d[0]) == pytest.approx(math.pi / 2, abs=1e-6)
    assert angle(d[1]) == pytest.approx(-math.pi / 2, abs=1e-6)
    # beyond the attraction zone: nothing -> keep the heading (zero desired vector)
    d = m.desired_direction(st([[10.0, 10.0], [10.0, 40.0]], [0.3, 0.0]))
    assert d.abs().max() == 0
    # orientation + attraction: mean of the two unit directions
    m3 = model(3)
    d = m3.desired_direction(st([[0.0, 0.0], [2.0, 0.0], [0.0, -10.0]], [0.0, 0.0, 0.0]))
    # agent 0: d_o = (1,0)+(1,0) -> (1, 0); d_a -> (0, -1); mean -> angle -pi/4
    assert angle(d[0]) == pytest.approx(-math.pi / 4, abs=1e-6)
    # repulsion overrides orientation/attraction
    d = m3.desired_direction(st([[0.0, 0.0], [0.5, 0.0], [0.0, -10.0]], [0.0, 0.0, 0.0]))
    assert angle(d[0]) == pytest.approx(-math.pi, abs=1e-6)


def test_blind_angle_hides_neighbours_behind():
    m = model()  # blind sector: 90 deg behind -> +-45 deg around the rear
    # agent 1 directly behind agent 0 (agent 0 heads +x, agent 1 at -x): not perceived by 0
    d = m.desired_direction(st([[10.0, 10.0], [0.0, 10.0]], [0.0, 0.0]))
    assert d[0].abs().max() == 0
    assert angle(d[1]) == pytest.approx(0.0, abs=1e-6)  # 1 sees 0 ahead and is attracted
    # 40 deg off the rear axis is inside the blind sector, 50 deg outside
    for deg, seen in [(40.0, False), (50.0, True)]:
        a = math.pi - math.radians(deg)
        p1 = [10 + 10 * math.cos(a), 10 + 10 * math.sin(a)]
        d = m.desired_direction(st([[10.0, 10.0], p1], [0.0, 0.0]))
        assert bool(d[0].abs().max() > 0) is seen
    # no blind angle: seen
    d = model(blind_angle_deg=0.0).desired_direction(st([[10.0, 10.0], [0.0, 10.0]], [0.0, 0.0]))
    assert angle(d[0]) == pytest.approx(-math.pi, abs=1e-6)


def test_turn_rate_limit_and_noise():
    m = model(turn_rate=0.1)
    s = st([[10.0, 10.0], [10.0, 20.0]], [0.0, 0.0])  # both want to turn by +-pi/2
    nxt, turn = m.step(s)
    assert turn.tolist() == pytest.approx([0.1, -0.1], abs=1e-6)
    assert nxt.heading.tolist() == pytest.approx([0.1, -0.1], abs=1e-6)
    # small desired changes are taken exactly
    m2 = model(turn_rate=1.0)
    _, turn = m2.step(st([[10.0, 10.0], [10.0, 12.0]], [0.0, 0.2]))
    assert turn.tolist() == pytest.approx([0.1, -0.1], abs=1e-6)
    # noise: seeded and reproducible, and never beyond the turn rate
    mn = model(10, noise_std=0.5, turn_rate=0.2)
    g1, g2, g3 = (torch.Generator().manual_seed(s) for s in (5, 5, 6))
    s0 = mn.initial_state((4,), side=20.0, generator=torch.Generator().manual_seed(0))
    r1, r2, r3 = mn.simulate(s0, 20, g1), mn.simulate(s0, 20, g2), mn.simulate(s0, 20, g3)
    assert torch.equal(r1.pos, r2.pos) and not torch.equal(r1.pos, r3.pos)
    assert r1.turn.abs().max() <= 0.2 + 1e-6
    assert r1.pos.shape == (4, 21, 10, 2) and r1.turn.shape == (4, 20, 10)


def test_predator_prey_rules():
    m = model(3, 1)
    # predator (agent 0) at the origin heading +x; prey 1 at 5 (threatened), prey 2 and 3 at 30
    pos = [[10.0, 10.0], [15.0, 10.0], [10.0, 40.0], [12.0, 40.0]]
    d = m.desired_direction(st(pos, [0.0, math.pi, 0.0, 0.0]))
    assert angle(d[0]) == pytest.approx(0.0, abs=1e-6)  # chases the nearest prey (prey 1)
    assert angle(d[1]) == pytest.approx(0.0, abs=1e-6)  # flees straight away from the predator
    # the threat overrides repulsion: put prey 2 right next to prey 1, on its escape path
    pos2 = [[10.0, 10.0], [15.0, 10.0], [15.5, 10.0], [12.0, 40.0]]
    d = m.desired_direction(st(pos2, [0.0, 0.0, 0.0, 0.0]))
    assert angle(d[1]) == pytest.approx(0.0, abs=1e-6)
    # the predator is no social neighbour: an unthreatened prey ignores it
    pos3 = [[10.0, 25.0], [10.0, 40.0], [30.0, 40.0], [45.0, 10.0]]  # predator 15 from prey 1
    d = m.desired_direction(st(pos3, [0.0, math.pi / 2, 0.0, 0.0]))
    assert angle(d[1]) == pytest.approx(0.0, abs=1e-6)  # attracted to prey 2 at +x only
    # no prey within the chase radius -> the predator heads for the prey's centre of mass
    far = [[0.0, 0.0], [30.0, 40.0], [40.0, 40.0], [50.0, 40.0]]  # centre (40, 40)
    d = m.desired_direction(st(far, [0.0, 0.0, 0.0, 0.0]))
    assert angle(d[0]) == pytest.approx(math.pi / 4, abs=1e-6)
    # a prey behind the predator (in its 90 deg blind sector) is not chased
    behind = [[20.0, 20.0], [14.0, 20.0], [40.0, 44.0], [44.0, 44.0]]
    d = m.desired_direction(st(behind, [0.0, 0.0, 0.0, 0.0]))
    centre = torch.tensor([(14 + 40 + 44) / 3 - 20, (20 + 44 + 44) / 3 - 20])
    assert angle(d[0]) == pytest.approx(angle(centre), abs=1e-5)
    # the predator's own speed and turn rate are used
    nxt, turn = m.step(st(far, [math.pi, 0.0, 0.0, 0.0]))
    assert abs(turn[0].item()) == pytest.approx(0.3, abs=1e-6)


def test_pursuit_and_escape_over_a_run():
    cfg = compose(["expert=couzin_predator_prey", "tracker=none", "expert.n_prey=12"])
    m = CouzinModel.from_cfg(cfg.expert, cfg.env)
    g = torch.Generator().manual_seed(0)
    ro = m.simulate(m.initial_state((8,), side=20.0, generator=g), 150, g)
    from ppgail.metrics.swarm import escape_alignment, nearest_prey_distance
    near = nearest_prey_distance(ro.pos)
    # the predator closes in from its start 20 units away and stays close
    assert near[:, :3].mean() > 1.5 * near[:, 50:].mean()
    assert near[:, 50:].mean() < 8.0
    # threatened prey swim away from the predator
    d = (ro.pos[..., 1:, :] - ro.pos[..., :1, :]).norm(dim=-1)
    threatened = d < 8.0
    esc = escape_alignment(ro.pos, ro.heading, torch.cat([torch.ones_like(threatened[..., :1]),
                                                          threatened], -1))
    assert torch.nanmean(esc[:, 1:]) > 0.5


def test_periodic_boundary_uses_the_minimum_image():
    m = model(boundary="periodic")
    d = m.desired_direction(st([[0.3, 10.0], [49.9, 10.0]], [math.pi / 2, math.pi / 2]))
    # 0.4 apart across the wall -> repulsion (agent 0 pushed to +x, away from the image at -0.1)
    assert angle(d[0]) == pytest.approx(0.0, abs=1e-5)
    nxt, _ = m.step(st([[49.0, 10.0], [10.0, 40.0]], [0.0, 0.0]))
    assert 0 <= nxt.pos[0, 0].item() < 50


def test_expert_turns_replay_exactly_in_the_arena():
    """The Couzin expert and the arena share kinematics: feeding the expert's heading changes
    as actions (action_from_turn) to the arena reproduces the expert trajectory."""
    m = model(6, 1, boundary="none", noise_std=0.05)
    g = torch.Generator().manual_seed(2)
    ro = m.simulate(m.initial_state((3,), side=15.0, generator=g), 30, g)
    arena = Arena(50.0, 50.0, 6, 1, 5.0, 5.0, 0.5, max_turn=0.3, max_speed=5.0, boundary="none")
    actions = action_from_turn(wrap_angle(ro.heading[:, 1:] - ro.heading[:, :-1]), 0.3)
    t = iter(range(30))
    rep = rollout(arena, ArenaState(ro.pos[:, 0], ro.heading[:, 0], ro.present[:, 0]),
                  lambda s, o: actions[:, next(t)], 30)
    assert torch.allclose(rep.pos, ro.pos, atol=1e-3)


def _states(n, steps, d_ro, worlds=3, seed=0):
    m = CouzinModel(n, r_repulsion=1.0, r_orientation=1.0 + d_ro, r_attraction=15.0 + d_ro,
                    blind_angle_deg=90.0, noise_std=0.05, turn_rate=math.radians(4),
                    prey_speed=3.0, step_size=0.1, width=100.0, height=100.0, boundary="none")
    g = torch.Generator().manual_seed(seed)
    ro = m.simulate(m.initial_state((worlds,), side=2 * n ** 0.5, generator=g), steps, g,
                    record_every=5)
    h = ro.pos.shape[1] // 2
    cl = largest_cluster(ro.pos[:, h:], 15.0 + d_ro)
    return polarization(ro.heading[:, h:], cl).mean(-1), milling(ro.pos[:, h:], ro.heading[:, h:], cl).mean(-1)


def test_couzin_2002_parallel_state_small():
    p, _ = _states(20, 400, 20.0)
    assert (p > 0.9).all(), p


def test_couzin_2002_torus_small():
    p, mi = _states(30, 1000, 2.0)
    assert (mi > 0.65).all() and (p < 0.35).all(), (p, mi)


def test_configs_and_validation():
    cfg = compose(["expert=couzin_2002", "tracker=none"])
    m = CouzinModel.from_cfg(cfg.expert, cfg.env)
    assert (m.n_prey, m.prey_speed, m.step_size, m.boundary) == (100, 3.0, 0.1, "none")
    assert m.turn_rate == pytest.approx(math.radians(4))
    cfg = compose(["expert=couzin_predator_prey", "tracker=none"])
    m = CouzinModel.from_cfg(cfg.expert, cfg.env)
    assert (m.n_agents, m.width, m.prey_speed, m.turn_rate) == (33, 50.0, 5.0, 0.25)
    assert m.speed.shape == (33,) and m.predator.threat_radius > 0

    def bad(node, key, value):
        c = cfg.copy()
        OmegaConf.update(c, f"{node}.{key}", value)
        return CouzinModel.from_cfg(c.expert, c.env)

    with pytest.raises(ValueError, match="r_repulsion <= expert.couzin.r_orientation"):
        bad("expert.couzin", "r_orientation", 0.5)
    with pytest.raises(ValueError, match="env.prey_speed must be"):
        bad("env", "prey_speed", 0.0)
    with pytest.raises(ValueError, match="expert.couzin.blind_angle_deg"):
        bad("expert.couzin", "blind_angle_deg", 400.0)
    with pytest.raises(ValueError, match="predator.threat_radius"):
        bad("expert.predator", "threat_radius", -1.0)
    with pytest.raises(ValueError, match="expert.couzin.turn_rate"):
        bad("expert.couzin", "turn_rate", 0.0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_runs_and_matches_cpu_without_noise():
    cpu, gpu = model(8, 1), model(8, 1, device="cuda")
    s = cpu.initial_state((4,), side=20.0, generator=torch.Generator().manual_seed(0))
    a = cpu.simulate(s, 20)
    b = gpu.simulate(s.to("cuda"), 20, torch.Generator(device="cuda").manual_seed(0))
    assert b.pos.device.type == "cuda"
    assert torch.allclose(a.pos, b.pos.cpu(), atol=1e-3)
