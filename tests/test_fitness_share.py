"""``trainer.stratify.fitness_share``: ES fitness stratified over attack transitions (the
threatened prey, the predator's frames near a prey), its pieces, wiring and errors."""

import pytest
import torch

from ppgail.stages import gail as job
from ppgail.train.rewards import stratified_mean
from ppgail.train.stratify import attack_transitions

PP = ["expert=couzin_predator_prey", "trainer=es"]


def test_attack_transitions_known_values():
    # one window, 3 frames, predator at the origin, prey at distance 1, 5 and 20
    pos = torch.zeros(1, 3, 4, 2)
    pos[0, :, 1, 0] = torch.tensor([1.0, 1.0, 9.0])    # near at frames 0 and 1
    pos[0, :, 2, 0] = torch.tensor([5.0, 9.0, 1.0])    # near at frame 0 and 2 (2 is no transition)
    pos[0, :, 3, 0] = 20.0
    present = torch.ones(1, 3, 4, dtype=torch.bool)
    a = attack_transitions(pos, present, 1, radius=8.0)
    assert a["prey"].tolist() == [[[True, True, False], [True, False, False]]]
    assert a["predator"].tolist() == [[[True], [True]]]
    a = attack_transitions(pos, present, 1, radius=3.0)
    assert a["prey"].tolist() == [[[True, False, False], [True, False, False]]]
    gone = present.clone()
    gone[0, 1, 1] = False           # an absent prey is never threatened
    assert attack_transitions(pos, gone, 1, 3.0)["prey"][0, 1].tolist() == [False, False, False]
    with pytest.raises(ValueError, match="trainer.stratify.radius must be > 0"):
        attack_transitions(pos, present, 1, 0.0)
    with pytest.raises(ValueError, match="one predator"):
        attack_transitions(pos, present, 0, 8.0)


def test_stratified_mean_weights_the_two_means_and_falls_back():
    total = torch.tensor([10.0, 4.0, 6.0])
    count = torch.tensor([10.0, 4.0, 3.0])
    att = torch.tensor([4.0, 0.0, 6.0])
    att_c = torch.tensor([2.0, 0.0, 3.0])
    out = stratified_mean(total, count, att, att_c, 0.5)
    # member 0: attack mean 2, rest mean 6/8; member 1: no attack -> rest mean 1; member 2: all attack -> 2
    torch.testing.assert_close(out, torch.tensor([0.5 * 2 + 0.5 * 0.75, 1.0, 2.0]))
    # share = the observed attack fraction gives back the plain mean
    torch.testing.assert_close(stratified_mean(total[:1], count[:1], att[:1], att_c[:1], 0.2),
                               total[:1] / count[:1])


def test_fitness_share_reaches_the_es_step(make_cfg):
    """The share changes the ES step against the same generation with the plain mean (raw
    fitness, not ranks: on the tiny config the ranks of four pairs can agree), and the
    generation logs which part of a member's transitions were attacks."""
    ov = (*PP, "es.rank_normalise=false")
    strat = job.build(make_cfg(*ov, "trainer.stratify.fitness_share=0.9"), torch.device("cpu"))
    ref = job.build(make_cfg(*ov), torch.device("cpu"))
    m_strat, _ = strat.generation_step()
    m_ref, _ = ref.generation_step()
    a, b = strat.policies["prey"].state_dict(), ref.policies["prey"].state_dict()
    assert any(not torch.equal(a[k], b[k]) for k in a)
    for role in ("predator", "prey"):
        assert 0.0 < m_strat[f"es/{role}/attack_transitions"] <= 1.0
        assert f"es/{role}/attack_transitions" not in m_ref
    assert m_strat["es/prey/attack_transitions"] < 1.0  # some prey are never near the predator


def test_fitness_share_errors_name_the_field(make_cfg):
    with pytest.raises(ValueError, match=r"fitness_share=1.5 must be in \[0, 1\]"):
        job.build(make_cfg(*PP, "trainer.stratify.fitness_share=1.5"), torch.device("cpu"))
    with pytest.raises(ValueError, match="fitness_share=0.5 needs a predator-prey expert"):
        job.build(make_cfg("expert=couzin_prey", "trainer.stratify.fitness_share=0.5"),
                  torch.device("cpu"))
    with pytest.raises(ValueError, match="fitness_share=0.5 does not combine with discriminator=joint"):
        job.build(make_cfg(*PP, "discriminator=joint", "critic.input=embedding", "trainer.stratify.fitness_share=0.5"),
                  torch.device("cpu"))
    with pytest.raises(ValueError, match="fitness_share=0.5 needs a role on ES"):
        job.build(make_cfg(PP[0], "trainer=ppo", "trainer.stratify.fitness_share=0.5"),
                  torch.device("cpu"))
