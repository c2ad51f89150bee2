"""``train.policy_starts``: ES perturbation rollouts that start from the states the rollout
policies reached themselves (GailTrainer.es_starts), its wiring and its errors."""

import pytest
import torch

from ppgail.stages import gail as job
from ppgail.train import run_state

PP = ["expert=couzin_predator_prey", "trainer=es"]


def _found_in(state_pos, frames):
    """Index of the frame of ``frames [E, S, A, 2]`` equal to ``state_pos [A, 2]`` (or None)."""
    hit = (frames == state_pos).flatten(-2).all(-1).nonzero()
    return None if len(hit) == 0 else tuple(hit[0].tolist())


def test_own_starts_are_states_the_rollout_policies_reached(make_cfg):
    tr = job.build(make_cfg(*PP, "train.policy_starts=0.5", "train.init_steps=8"), torch.device("cpu"))
    col = tr.collect_policy()
    init, own = tr.es_starts(4, col)
    assert own == 2 and init.pos.shape[0] == 4 and init.present.dtype == torch.bool
    expert_frame0 = tr.ds.pos[:, 0].float()                       # [W, A, 2]
    for i in range(2):   # the expert starts: frame 0 of expert windows
        assert _found_in(init.pos[i], expert_frame0[None]) is not None
    for i in (2, 3):     # the policies' own: a generated frame 1..S of the rollout just collected
        where = _found_in(init.pos[i], col.pos[:, 1:])
        assert where is not None
        e, f = where
        assert torch.equal(init.heading[i], col.heading[e, f + 1].float())
        assert _found_in(init.pos[i], expert_frame0[None]) is None


def test_without_the_share_every_start_is_an_expert_state_and_needs_no_rollout(make_cfg):
    tr = job.build(make_cfg(*PP), torch.device("cpu"))
    init, own = tr.es_starts(3, None)
    assert own == 0 and init.pos.shape[0] == 3
    with pytest.raises(ValueError, match="needs this generation's collected rollout"):
        tr.policy_starts = 1.0
        tr.es_starts(3, None)


def test_es_learns_from_the_own_starts(make_cfg):
    """The share reaches the ES step: the ES steps (hence the policies) differ from the same
    run on expert starts only. (Raw fitness, not ranks: on the tiny config the ranks of four
    pairs can agree although every fitness value differs.)"""
    ov = (*PP, "train.num_generations=2", "train.init_steps=12", "es.rank_normalise=false")
    own = job.run(make_cfg(*ov, "train.policy_starts=1.0", "run_name=own"))
    ref = job.run(make_cfg(*ov, "run_name=ref"))
    a = run_state.load(own.run_dir + "/last.pt")["state"]["policies"]["prey"]
    b = run_state.load(ref.run_dir + "/last.pt")["state"]["policies"]["prey"]
    assert any(not torch.equal(a[k], b[k]) for k in a)
    hist = run_state.load(own.run_dir + "/last.pt")["state"]
    assert hist["generation"] == 2


def test_policy_starts_errors_name_the_field(make_cfg):
    with pytest.raises(ValueError, match=r"train.policy_starts must be in \[0, 1\].*got 1.5"):
        job.build(make_cfg(*PP, "train.policy_starts=1.5"), torch.device("cpu"))
    with pytest.raises(ValueError, match=r"train.policy_starts=0.5 sets where ES rollouts start.*trainer=ppo"):
        job.build(make_cfg(*PP[:1], "trainer=ppo", "train.policy_starts=0.5"), torch.device("cpu"))
