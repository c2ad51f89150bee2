"""``trainer.stratify.critic_share``: each critic's loss (eq. 13) stratified over attack
transitions (threatened prey, the predator's frames near a prey), its pieces, wiring, errors."""

import pytest
import torch

from ppgail.models.critic import critic_loss, stratified_masked_mean
from ppgail.sim.rollout import Windows
from ppgail.stages import gail as job
from ppgail.train.stratify import attack_transitions, window_attack_transitions

PP = ["expert=couzin_predator_prey", "trainer=ppo"]


def prey_windows(ranges, present=None):
    """One prey, 1 window, frames with the predator (row 0) at ``ranges`` (diagonals) ahead."""
    T = len(ranges)
    x = torch.zeros(1, T, 1, 2, 5)
    x[0, :, 0, 0, 0] = 1.0                       # the predator flag
    x[0, :, 0, 0, 1] = torch.tensor(ranges)      # dx; dy = 0
    x[0, :, 0, 1, 1] = 0.001                     # a prey neighbour, always close
    mask = torch.ones(1, T, 1, 2, dtype=torch.bool)
    if present is not None:
        mask[0, :, 0, 0] = torch.tensor(present)
    return Windows(x, mask, torch.ones(1, T, 1, dtype=torch.bool))


def test_window_attack_transitions_known_values():
    w = prey_windows([0.01, 0.05, 0.01, 0.01])   # x 100 = 1, 5, 1, 1 arena units
    hit = window_attack_transitions(w, "prey", 1, radius=2.0, dist_scale=100.0)
    assert hit.tolist() == [[[True], [False], [True]]]   # first frame of each transition
    gone = prey_windows([0.01, 0.01, 0.01], present=[True, False, True])
    assert window_attack_transitions(gone, "prey", 1, 2.0, 100.0).tolist() == [[[True], [False]]]
    # the predator: any present row closer than the radius
    x = torch.zeros(1, 3, 1, 2, 4)
    x[0, :, 0, 0, 0] = torch.tensor([0.01, 0.09, 0.09])
    x[0, :, 0, 1, 1] = torch.tensor([0.09, 0.09, 0.01])
    pw = Windows(x, torch.ones(1, 3, 1, 2, dtype=torch.bool), torch.ones(1, 3, 1, dtype=torch.bool))
    assert window_attack_transitions(pw, "predator", 1, 2.0, 100.0).tolist() == [[[True], [False]]]
    with pytest.raises(ValueError, match="trainer.stratify.radius must be > 0"):
        window_attack_transitions(w, "prey", 1, 0.0, 100.0)
    with pytest.raises(ValueError, match="critic_share / bc_share need a predator-prey expert with one predator"):
        window_attack_transitions(w, "prey", 0, 2.0, 100.0)


def test_the_window_criterion_is_the_position_criterion(make_cfg):
    """On expert windows, the attack transitions read from the features are those of the
    positions (:func:`attack_transitions`, the criterion of ``fitness_share``)."""
    tr = job.build(make_cfg(*PP), torch.device("cpu"))
    idx = tr.start_indices(16)
    pos, present = tr.ds.pos[idx], tr.ds.present[idx]
    for radius in (3.0, 8.0):
        ref = attack_transitions(pos, present, 1, radius)
        for role in ("predator", "prey"):
            got = window_attack_transitions(tr.expert_windows(role, idx), role, 1, radius,
                                            tr.arena.dist_scale)
            valid = present[:, :-1] & present[:, 1:]
            valid = valid[..., :1] if role == "predator" else valid[..., 1:]
            assert torch.equal(got & valid, ref[role] & valid), (role, radius)
        assert 0 < int(ref["prey"].sum()) < ref["prey"].numel()


def test_stratified_masked_mean_weights_the_strata_and_falls_back():
    v = torch.tensor([1.0, 2.0, 3.0, 10.0])
    mask = torch.tensor([True, True, True, False])
    att = torch.tensor([True, False, False, True])
    # attack mean 1 (the masked-out 10 is ignored), rest mean 2.5
    torch.testing.assert_close(stratified_masked_mean(v, mask, att, 0.5), torch.tensor(1.75))
    torch.testing.assert_close(stratified_masked_mean(v, mask, att, 1.0), torch.tensor(1.0))
    torch.testing.assert_close(stratified_masked_mean(v, mask, att, None), torch.tensor(2.0))
    none = torch.zeros(4, dtype=torch.bool)  # one stratum empty: the plain mean
    torch.testing.assert_close(stratified_masked_mean(v, mask, none, 0.9), torch.tensor(2.0))


def test_with_share_one_only_attack_transitions_move_the_critic_expectations():
    torch.manual_seed(0)
    critic = torch.nn.Linear(3, 1)
    lin = lambda h: critic(h)[..., 0]  # noqa: E731
    real, fake = torch.randn(4, 5, 3), torch.randn(4, 5, 3)
    att = torch.rand(4, 5) < 0.3
    fake2 = fake.clone()
    fake2[~att] += 5.0                     # change only the non-attack policy transitions
    kw = dict(real_attack=att, fake_attack=att, attack_share=1.0)
    _, s1 = critic_loss(lin, real, fake, 10.0, generator=torch.Generator().manual_seed(1), **kw)
    _, s2 = critic_loss(lin, real, fake2, 10.0, generator=torch.Generator().manual_seed(1), **kw)
    assert s1["critic/fake"] == pytest.approx(s2["critic/fake"])
    _, p1 = critic_loss(lin, real, fake, 10.0, generator=torch.Generator().manual_seed(1))
    _, p2 = critic_loss(lin, real, fake2, 10.0, generator=torch.Generator().manual_seed(1))
    assert p1["critic/fake"] != pytest.approx(p2["critic/fake"])


def test_critic_share_reaches_the_critic_step_and_logs_the_shares(make_cfg):
    def first_step(*extra):
        tr = job.build(make_cfg(*PP, *extra), torch.device("cpu"))
        return tr, tr.update_critics(tr.collect_policy().windows, 0)

    strat, m = first_step("trainer.stratify.critic_share={prey:0.9}")
    ref, m_ref = first_step()
    a, b = strat.critics["prey"].state_dict(), ref.critics["prey"].state_dict()
    assert any(not torch.equal(a[k], b[k]) for k in a)
    a, b = strat.critics["predator"].state_dict(), ref.critics["predator"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)          # the predator's critic is unstratified
    assert 0.0 < m["critic/prey/attack_transitions_expert"] < 1.0
    assert 0.0 <= m["critic/prey/attack_transitions_policy"] <= 1.0
    assert "critic/predator/attack_transitions_expert" not in m
    assert "critic/prey/attack_transitions_expert" not in m_ref


def test_critic_share_errors_name_the_field(make_cfg):
    with pytest.raises(ValueError, match=r"critic_share = 1.5: expected a number in \[0, 1\]"):
        job.build(make_cfg(*PP, "trainer.stratify.critic_share=1.5"), torch.device("cpu"))
    with pytest.raises(ValueError, match=r"critic_share = \{'fish': 0.5\}"):
        job.build(make_cfg(*PP, "trainer.stratify.critic_share={fish:0.5}"), torch.device("cpu"))
    with pytest.raises(ValueError, match="critic_share = 0.5 needs a predator-prey expert"):
        job.build(make_cfg("expert=couzin_prey", "trainer.stratify.critic_share=0.5"), torch.device("cpu"))
    with pytest.raises(ValueError, match="critic_share = 0.5 does not combine with discriminator=joint"):
        job.build(make_cfg(PP[0], "trainer=es", "discriminator=joint", "critic.input=embedding",
                           "trainer.stratify.critic_share=0.5"),
                  torch.device("cpu"))


# -- trainer.stratify.bc_share: the gradient trainers' BC term over attack frames -------------

def test_bc_share_one_fits_only_the_attack_frames(make_cfg):
    """With ``bc_share={prey: 1}`` the prey's BC loss is the error on the attack frames
    alone: it ignores a policy change that only moves the actions of prey far from the
    predator, which the plain BC loss sees."""
    from ppgail.train.bptt import expert_bc_fn
    from ppgail.train.stratify import window_attack_frames

    tr = job.build(make_cfg(*PP), torch.device("cpu"))
    ds, ds_scale = tr.ds, tr.arena.dist_scale
    t = ds.roles["prey"]
    att = window_attack_frames(t.x, t.mask, "prey", 1, 8.0, ds_scale)
    assert 0 < int(att.sum()) < int(t.agent_mask.sum())

    class Shift(torch.nn.Module):
        """The prey policy, plus ``delta`` on every frame that is not an attack frame."""

        def __init__(self, pol, delta):
            super().__init__()
            self.pol, self.delta = pol, delta

        def forward(self, x, m, deterministic=True):
            a = self.pol(x, m, deterministic=deterministic)
            far = ~window_attack_frames(x, m, "prey", 1, 8.0, ds_scale)
            return a + self.delta * far

    def losses(share):
        fn = expert_bc_fn(ds, 8, share=share, radius=8.0, dist_scale=ds_scale)
        out = []
        for delta in (0.0, 0.5):
            with torch.no_grad():
                out.append(float(fn({"prey": Shift(tr.policies["prey"], delta)},
                                    torch.Generator().manual_seed(3))["prey"]))
        return out

    strat = losses({"prey": 1.0})
    plain = losses(None)
    assert strat[0] == pytest.approx(strat[1])
    assert plain[1] > plain[0] + 0.01


def test_bc_share_reaches_the_ppo_update_and_errors_name_the_field(make_cfg):
    a = job.build(make_cfg(*PP, "trainer.bc_weight=1.0", "trainer.stratify.bc_share={prey:1.0}"),
                  torch.device("cpu"))
    b = job.build(make_cfg(*PP, "trainer.bc_weight=1.0", "trainer.stratify.bc_share=null"), torch.device("cpu"))
    assert a.bc_share == {"prey": 1.0} and b.bc_share == {}
    ma, mb = a.updater.step(), b.updater.step()
    assert ma["ppo/prey/bc"] != pytest.approx(mb["ppo/prey/bc"])
    assert ma["ppo/predator/bc"] == pytest.approx(mb["ppo/predator/bc"])
    with pytest.raises(ValueError, match=r"bc_share = 2.0: expected a number in \[0, 1\]"):
        job.build(make_cfg(*PP, "trainer.stratify.bc_share=2.0"), torch.device("cpu"))


def test_bc_share_reaches_the_es_bc_term(make_cfg):
    """``train.bc_weight`` (ES: fitness - w x BC MSE) takes the same stratified mean: with
    share 1 it is the members' error on the attack frames alone."""
    ov = (PP[0], "trainer=es", "lever=bc_kept")
    a = job.build(make_cfg(*ov, "trainer.stratify.bc_share={prey:1.0}"), torch.device("cpu"))
    b = job.build(make_cfg(*ov, "trainer.stratify.bc_share=null"), torch.device("cpu"))
    ma, _ = a.generation_step()
    mb, _ = b.generation_step()
    assert ma["es/prey/bc_mse"] != pytest.approx(mb["es/prey/bc_mse"])
    assert ma["es/predator/bc_mse"] == pytest.approx(mb["es/predator/bc_mse"])
