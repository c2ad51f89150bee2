"""``critic.school`` (ppgail.train.school): the school's order parameters per frame, a critic
that learns to tell an ordered school from a dispersed one, its place in the ES fitness,
resume, and its errors."""

import math
from types import SimpleNamespace

import pytest
import torch

from ppgail.stages import gail as job
from ppgail.train import run_state
from ppgail.train.school import SchoolCritic, cut_windows, school_features, transitions

PP = ["expert=couzin_predator_prey", "trainer=es"]
SCHOOL = ["critic.school.weight=1.0"]


def _scene():
    """Predator at the origin, three prey at distance 3 / 4 / 5 on the x axis, all heading +x."""
    pos = torch.tensor([[0.0, 0.0], [3.0, 0.0], [4.0, 0.0], [5.0, 0.0]])
    return pos, torch.zeros(4), torch.ones(4, dtype=torch.bool)


def test_school_features_have_known_values_and_ignore_rotation_and_translation():
    pos, hd, pr = _scene()
    f, v = school_features(pos, hd, pr, 1, 10.0)
    assert bool(v)
    # polarization 1, milling 0 (all radii along the heading), sparsity 2/3 / 10, distance 4 / 10
    assert f.tolist() == pytest.approx([1.0, 0.0, (1 + 0 + 1) / 3 / 10, 0.4], abs=1e-6)
    rot = torch.tensor([[math.cos(1.0), -math.sin(1.0)], [math.sin(1.0), math.cos(1.0)]])
    f2, _ = school_features(pos @ rot.T + torch.tensor([7.0, -2.0]), hd + 1.0, pr, 1, 10.0)
    assert torch.allclose(f, f2, atol=1e-5)
    hd_opp = torch.tensor([0.0, 0.0, math.pi, 0.0])
    assert school_features(pos, hd_opp, pr, 1, 10.0)[0][0] == pytest.approx(1 / 3, abs=1e-6)


def test_a_frame_without_predator_or_with_one_prey_is_invalid_and_transitions_pair_frames():
    pos, hd, pr = _scene()
    no_pred = pr.clone()
    no_pred[0] = False
    one_prey = torch.tensor([True, True, False, False])
    _, v = school_features(torch.stack([pos] * 3), torch.stack([hd] * 3), torch.stack([pr, no_pred, one_prey]), 1, 10.0)
    assert v.tolist() == [True, False, False]
    f = torch.arange(12.0).reshape(3, 4)
    x, tv = transitions(f, torch.tensor([True, True, False]))
    assert x.shape == (2, 8) and tv.tolist() == [True, False]
    assert x[0].tolist() == [0, 1, 2, 3, 4, 4, 4, 4]


def test_cut_windows_are_contiguous_frames_of_one_episode():
    pos = torch.arange(2 * 9 * 3 * 2, dtype=torch.float).reshape(2, 9, 3, 2)
    p, h, m = cut_windows(pos, pos[..., 0], torch.ones(2, 9, 3, dtype=torch.bool), 4, 5,
                          torch.Generator().manual_seed(0))
    assert p.shape == (5, 4, 3, 2) and h.shape == (5, 4, 3) and m.dtype == torch.bool
    assert torch.all(p[:, 1:, 0, 0] - p[:, :-1, 0, 0] == 6)      # consecutive frames
    with pytest.raises(ValueError, match="shorter than one window"):
        cut_windows(pos, pos[..., 0], torch.ones(2, 9, 3, dtype=torch.bool), 10, 1)


def _schools(n, ordered, g):
    """``n`` windows of 4 frames, 1 predator + 8 prey swimming straight; heading all 0.3
    (ordered) or uniform at random (dispersed)."""
    A = 9
    head = (torch.full((n, 1, A), 0.3) if ordered else torch.rand(n, 1, A, generator=g) * 2 * math.pi)
    head = head.expand(n, 4, A).clone()
    start = torch.rand(n, 1, A, 2, generator=g) * 10
    u = torch.stack([head.cos(), head.sin()], -1)
    pos = start + torch.arange(4.0)[None, :, None, None] * u
    return pos, head, torch.ones(n, 4, A, dtype=torch.bool)


def test_the_school_critic_learns_to_score_an_ordered_school_above_a_dispersed_one():
    g = torch.Generator().manual_seed(0)
    expert = _schools(256, True, g)
    ds = SimpleNamespace(n_predators=1, split={"train": torch.arange(256)}, pos=expert[0], heading=expert[1],
                         present=expert[2])
    cfg = SimpleNamespace(weight=1.0, roles=["prey"], lr=5e-3, lambda_gp=5.0, balance=1)
    torch.manual_seed(0)  # test code: critic init only
    sc = SchoolCritic(cfg, ds, (16, 8), 20.0, torch.device("cpu"))
    disp = _schools(256, False, g)

    def gap():
        return float(sc.score(*expert)[0].mean() - sc.score(*disp)[0].mean())

    before = gap()
    for _ in range(150):
        sc.update(expert, disp, g)
    assert gap() > before + 0.5
    # member scores: [P, E, S, A] rollouts -> one value per member, the ordered member higher
    pop = tuple(torch.stack([a[:2], b[:2]]) for a, b in zip(expert, disp, strict=True))
    ms = sc.member_score(*pop)
    assert ms.shape == (2,) and ms[0] > ms[1]


def test_the_school_score_enters_the_es_fitness_and_resumes(make_cfg, tmp_path):
    on = job.run(make_cfg(*PP, *SCHOOL, "train.num_generations=2", "run_name=school"))
    off = job.run(make_cfg(*PP, "train.num_generations=2", "run_name=plain"))
    a = run_state.load(on.run_dir + "/last.pt")["state"]
    b = run_state.load(off.run_dir + "/last.pt")["state"]
    assert a["school"] is not None and b["school"] is None
    assert any(not torch.equal(a["policies"]["prey"][k], b["policies"]["prey"][k]) for k in a["policies"]["prey"])
    tr = job.build(make_cfg(*PP, *SCHOOL), torch.device("cpu"))
    from ppgail.train.evaluation import Evaluator

    run_state.load_trainer_state(tr, Evaluator(tr), a, tmp_path)
    for k, t in tr.school.critic.state_dict().items():
        assert torch.equal(t, a["school"]["critic"][k])
    with pytest.raises(run_state.ResumeError, match="without critic.school"):
        run_state.load_trainer_state(tr, Evaluator(tr), b, tmp_path)


def test_school_critic_errors_name_the_field(make_cfg):
    with pytest.raises(ValueError, match=r"critic.school.roles=\['predator'\]: \['predator'\] not among the roles ES"):
        job.build(make_cfg(*PP[:1], "trainer=ppo_predator", *SCHOOL, "critic.school.roles=[predator]"),
                  torch.device("cpu"))
