"""That GAIL-ES learns at all (issue "Measure what the policies learned, honestly", item 6).

``experiment=sanity_straight`` is a tiny, clearly learnable expert: Couzin prey that swim
straight in an arena without walls. A fixed-seed run of 100 generations must bring the
encoder-free held-out distance (``feat_sinkhorn`` on speed and turn, no trained network) far
below that of its own random initial policies, and must not move at all with the ES update
switched off (``es.prey.lr=0``). Both policies are scored on the same held-out draws (same
start states, same expert batches, same action noise), so the comparison is paired.
"""

import copy
import statistics

import pytest
import torch

from ppgail.stages import gail as job
from ppgail.train.evaluation import Evaluator


def _held_out_distance(ev: Evaluator, policies: dict) -> float:
    return statistics.mean(ev.held_out(policies, 4, "learning-test")["prey"]["feat_sinkhorn"])


@pytest.mark.parametrize("es_lr", [0.1, 0.0])
def test_gail_es_learns_to_swim_straight_and_not_without_its_update(make_cfg, es_lr):
    cfg = make_cfg("experiment=sanity_straight", "tracker=none", f"es.prey.lr={es_lr}", tiny=False)
    tr = job.build(cfg, torch.device("cpu"))
    ev = Evaluator(tr, split="val")
    start = copy.deepcopy(tr.rollout_policies())
    for g in range(int(cfg.train.num_generations)):
        tr.generation = g
        tr.generation_step(None)
    before = _held_out_distance(ev, start)
    after = _held_out_distance(ev, tr.rollout_policies())
    if es_lr > 0:
        # measured on seed 0: 1.85 -> 0.16; tuning seeds 0-5 end at 0.01-0.18 x their start
        assert after < 0.3 * before, (before, after)
    else:  # the update switched off: the same policies on the same draws
        assert after == pytest.approx(before, rel=1e-9), (before, after)


def test_a_collapsed_encoder_is_measured_and_warned_about(make_cfg, caplog):
    """The tiny 2-epoch encoder collapses (docs/results.md "Sanity"): its spread is ~0, and the
    job warns when a critic would read that embedding, not when it reads the features."""
    from ppgail.stages.gail import COLLAPSED_STD, warn_collapsed_encoder

    cfg = make_cfg("experiment=sanity_straight", "tracker=none", tiny=False)
    tr = job.build(cfg, torch.device("cpu"))
    spread = Evaluator(tr, split="train").embedding_spread()
    assert set(spread) == {"prey"} and 0 <= spread["prey"] < COLLAPSED_STD
    with caplog.at_level("WARNING", logger="ppgail.stages.gail"):
        assert warn_collapsed_encoder(spread, "embedding") == ["prey"]
        assert "prey encoder is collapsed" in caplog.text and "critic.input=features" in caplog.text
        assert warn_collapsed_encoder(spread, "features") == []
        assert warn_collapsed_encoder({"prey": 0.8}, "both") == []
        # per role: only the roles whose critic reads the embedding
        assert warn_collapsed_encoder({"prey": 0.0, "predator": 0.0}, {"predator": "features", "prey": "both"}) == ["prey"]
