"""Checkpoints: round trips, layout checks with clear errors, the encoder stage."""

import pytest
import torch

from ppgail.models.checkpoint import (
    CheckpointError,
    load_checkpoint,
    load_modules,
    save_checkpoint,
    save_modules,
)
from ppgail.models.critic import Critic
from ppgail.models.encoder import TransitionEncoder
from ppgail.models.policy import ModularPolicy

LAYOUT = {"prey": {"role": "prey", "channels": ["flag", "dx", "dy", "vx", "vy"],
                   "in_features": 5}}


def test_modules_round_trip(tmp_path):
    torch.manual_seed(0)
    mods = {"policy": ModularPolicy(5, (8, 4, 4), sigma_min=0.01),
            "encoder": TransitionEncoder(5, 6, 3, 8), "critic": Critic(6, (8, 4, 4))}
    path = save_modules(tmp_path / "m.pt", mods, config={"seed": 3}, meta={"layout": LAYOUT})
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]  # no temporary left behind
    back = load_modules(path, {"layout": LAYOUT})
    x = torch.rand(2, 3, 4, 6, 5)
    m = torch.rand(2, 3, 4, 6) > 0.3
    assert back["policy"].sigma_min == 0.01
    assert torch.equal(back["policy"](x, m, deterministic=True), mods["policy"](x, m, deterministic=True))
    assert torch.equal(back["encoder"](x, m), mods["encoder"](x, m))
    h = torch.randn(3, 6)
    assert torch.equal(back["critic"](h), mods["critic"](h))
    with pytest.raises(CheckpointError, match="expected ModularPolicy"):
        load_modules(path, kind=ModularPolicy)


def test_mismatched_layout_names_the_field(tmp_path):
    path = save_checkpoint(tmp_path / "c.pt", {"w": torch.ones(2)}, {"a": 1}, {"layout": LAYOUT})
    ok = load_checkpoint(path, {"layout": LAYOUT})
    assert torch.equal(ok["state"]["w"], torch.ones(2)) and ok["config"] == {"a": 1}
    prey_only = {"prey": {"role": "prey", "channels": ["dx", "dy", "vx", "vy"], "in_features": 4}}
    with pytest.raises(CheckpointError, match=r"meta\.layout\.prey\.channels is \['flag'"):
        load_checkpoint(path, {"layout": prey_only})
    with pytest.raises(CheckpointError, match=r"meta\.layout\.predator is missing"):
        load_checkpoint(path, {"layout": {**LAYOUT, "predator": {"in_features": 4}}})
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(tmp_path / "junk.pt")


def test_encoder_stage_saves_frozen_encoders_for_the_layout(make_cfg):
    from ppgail.data.tensors import load_dataset
    from ppgail.stages import encoder as encoder_stage
    from ppgail.train.vicreg import load_encoders

    cfg = make_cfg("expert=couzin_prey")
    res = encoder_stage.run(cfg)
    assert set(res.summary) == {"prey"} and res.path.exists()
    for k in ("invariance", "variance", "covariance", "loss", "embedding_std"):
        assert k in res.summary["prey"]
    ds = load_dataset(cfg.paths.tensors, "cpu")
    enc = load_encoders(res.path, ds=ds)["prey"]
    assert not any(p.requires_grad for p in enc.parameters())
    t = ds.roles["prey"]
    h = enc(t.x[:3, ..., :-1], t.mask[:3], t.agent_mask[:3])
    assert h.shape == (3, t.x.shape[1] - 1, t.x.shape[2], 2 * cfg.encoder.z_dim)
    assert torch.equal(h, res.encoders["prey"](t.x[:3, ..., :-1], t.mask[:3], t.agent_mask[:3]))
    # the prey-only encoder refuses a dataset with the predator flag channel
    class Fake:
        roles = {"prey": type("R", (), {"channels": ("flag", "dx", "dy", "vx", "vy", "action"),
                                        "x": torch.zeros(1, 1, 1, 1, 6)})()}
    with pytest.raises(CheckpointError, match=r"layout\.prey\.channels"):
        load_encoders(res.path, ds=Fake())


def test_last_pt_gives_the_policies_the_run_rolled_out(make_cfg):
    """``last.pt`` holds the online weights (to resume) and the EMA; what the evaluate stage
    loads from it must be the EMA weights the run itself rolled out and judged at the end."""
    import copy

    from ppgail.models.checkpoint import load_policies
    from ppgail.stages import gail as job

    end = {}

    def watch(trainer, metrics):
        end["rollout"] = {r: copy.deepcopy(p.state_dict()) for r, p in trainer.rollout_policies().items()}
        end["online"] = {r: copy.deepcopy(p.state_dict()) for r, p in trainer.policies.items()}
        end["ds"] = trainer.ds

    cfg = make_cfg("train.num_generations=4", "stabiliser.ema.start=1", "stabiliser.ema.every=1")
    s = job.run(cfg, callback=watch)
    got, _ = load_policies(s.run_dir + "/last.pt", end["ds"], cfg.policy)
    w = got["prey"].state_dict()
    assert any(not torch.equal(end["online"]["prey"][k], end["rollout"]["prey"][k]) for k in w)
    for k, v in w.items():
        assert torch.equal(v, end["rollout"]["prey"][k]), k
