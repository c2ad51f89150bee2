"""``policy.hidden_by_role``: one role's hidden widths apart from ``policy.hidden``."""

import pytest
import torch
from omegaconf import OmegaConf

from ppgail.config import ConfigError, validate_config
from ppgail.data.fingerprint import expected
from ppgail.models.policy import ModularPolicy, role_hidden

PP = ("expert=couzin_predator_prey", "lever=chase")  # BC's noise as fitted: GAIL starts at BC's weights
WIDE = "policy.hidden_by_role.prey=[24,12,6]"


def widths(pol: ModularPolicy) -> list[int]:
    """The hidden widths actually built (the PIN's layers but the last)."""
    return [m.out_features for m in pol.pin.modules() if isinstance(m, torch.nn.Linear)][:-1]


def test_role_hidden_falls_back_to_the_shared_widths():
    cfg = OmegaConf.create({"hidden": [64, 32, 16], "hidden_by_role": {"predator": None, "prey": [8, 4]}})
    assert role_hidden(cfg, "prey") == (8, 4)
    assert role_hidden(cfg, "predator") == (64, 32, 16)
    assert role_hidden(cfg, None) == (64, 32, 16)
    assert role_hidden(OmegaConf.create({"hidden": [5]}), "prey") == (5,)  # a config from before the key
    pol = ModularPolicy.from_cfg(OmegaConf.merge(cfg, {"sigma_min": 1e-3}), 5, "prey")
    assert widths(pol) == [8, 4] and pol.init_kwargs()["hidden"] == [8, 4]


def test_bad_widths_name_the_field(make_cfg):
    for bad, field in (("policy.hidden_by_role.prey=[0,4]", "policy.hidden_by_role"),
                       ("policy.hidden_by_role.prey=[]", "policy.hidden_by_role"),
                       ("policy.hidden=[]", "policy.hidden")):
        with pytest.raises(ConfigError, match=rf"config field {field} = .*expected"):
            validate_config(make_cfg(*PP, bad))
    validate_config(make_cfg(*PP, WIDE))


def test_the_bc_fingerprint_holds_the_role_widths_only_when_set(make_cfg):
    base = make_cfg(*PP)
    fp = expected(base, "bc")
    assert not any(k.startswith("policy.hidden_by_role") for k in fp.items)
    legacy = make_cfg(*PP)
    OmegaConf.set_struct(legacy, False)
    del legacy.policy["hidden_by_role"]  # a config from before the option: the same artefact
    assert expected(legacy, "bc").digest == fp.digest
    wide = expected(make_cfg(*PP, WIDE), "bc")
    assert wide.digest != fp.digest and wide.items["policy.hidden_by_role.prey"] == [24, 12, 6]


def test_bc_and_gail_build_each_role_at_its_own_width(make_cfg):
    """The BC stage fits the prey at its own width, GAIL (ES, with bc_pretrain) starts from those
    weights, runs its population forward per role, and its checkpoint reads back at the widths."""
    from ppgail.models.checkpoint import build_policies, load_policies
    from ppgail.stages import bc as bc_stage
    from ppgail.stages import gail as job
    from ppgail.stages import inputs
    from ppgail.train.bc import load_bc
    from ppgail.train.gail import GailTrainer

    cfg = make_cfg(*PP, WIDE, "bc.max_epochs=2", "stabiliser=[bc_pretrain]", "train.num_generations=1")
    bc_stage.run(cfg)
    ds = inputs.expert_dataset(cfg, "cpu")
    bc = load_bc(cfg.paths.bc, ds, "cpu")
    assert widths(bc["prey"]) == [24, 12, 6]
    assert widths(bc["predator"]) == list(cfg.policy.hidden) == [16, 8, 4]
    tr = GailTrainer(cfg, ds, inputs.encoders(cfg, ds, "cpu"), torch.device("cpu"), bc=bc)
    for role in ("predator", "prey"):
        assert torch.equal(tr.policies[role].get_flat("pin"), bc[role].get_flat("pin"))
    res = job.run(cfg)
    pols, _ = load_policies(res.run_dir + "/last.pt", ds, cfg.policy)
    assert widths(pols["prey"]) == [24, 12, 6] and widths(pols["predator"]) == [16, 8, 4]
    # a checkpoint without stored kwargs rebuilds each role from the config, at its width
    bare = {"policies": {r: p.state_dict() for r, p in bc.items()}}
    rebuilt = build_policies(bare, ds, cfg.policy, "cpu", "a checkpoint without policy_kwargs")
    assert widths(rebuilt["prey"]) == [24, 12, 6] and widths(rebuilt["predator"]) == [16, 8, 4]
    assert torch.equal(rebuilt["prey"].get_flat("an"), bc["prey"].get_flat("an"))
