"""Every option of every config group composes and its ``_target_`` nodes instantiate."""

from pathlib import Path

import pytest
from hydra.errors import ConfigCompositionException
from hydra.utils import instantiate
from omegaconf import DictConfig

from ppgail.config import (
    CONF_DIR,
    ConfigError,
    active_stabilisers,
    compose,
    to_container,
    validate_config,
)

MULTI_SELECT = {"stabiliser"}


def _options():
    for group in sorted(p for p in CONF_DIR.iterdir() if p.is_dir() and p.name != "hydra"):
        for f in sorted(group.rglob("*.yaml")):
            name = f.relative_to(group).with_suffix("").as_posix()
            yield group.name, name


def _targets(node, path=""):
    if isinstance(node, DictConfig):
        if "_target_" in node:
            yield path, node
        for k in node.keys():
            if k == "hydra":
                continue
            yield from _targets(node._get_node(k), f"{path}.{k}" if path else str(k))


OPTIONS = list(_options())


def test_groups_exist():
    groups = {g for g, _ in OPTIONS}
    expected = {"paths", "expert", "env", "policy", "encoder", "critic", "es", "stabiliser",
                "reward", "discriminator", "tracker", "experiment", "debug", "windows"}
    assert expected <= groups, expected - groups


@pytest.mark.parametrize("group,option", OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_every_option_composes_and_instantiates(group, option, tmp_path):
    value = f"[{option}]" if group in MULTI_SELECT else option
    cfg = compose([f"{group}={value}"], root=tmp_path)
    # resolve everything a job reads (interpolations must point at existing keys)
    to_container(cfg)
    validate_config(cfg)
    for path, node in _targets(cfg):
        obj = instantiate(node)
        assert obj is not None, path


def test_default_is_couzin_prey_with_thesis_arena(tmp_path):
    cfg = compose([], root=tmp_path)
    assert cfg.expert.name == "couzin_prey"
    assert (cfg.env.width, cfg.env.height, cfg.env.prey_speed, cfg.env.step_size,
            cfg.env.max_turn) == (50.0, 50.0, 5.0, 0.5, 0.25)
    assert Path(cfg.paths.tracks).parent.parent == Path(cfg.paths.data)


def test_expert_selects_its_arena_but_cli_wins(tmp_path):
    assert compose(["expert=video"], root=tmp_path).env.width == 2160.0
    assert compose(["expert=video", "env=couzin"], root=tmp_path).env.width == 50.0


def test_paths_follow_one_override(tmp_path):
    cfg = compose(["paths.data=/elsewhere/d"], root=tmp_path)
    for key in ("tracks", "tensors", "encoder", "bc"):
        assert cfg.paths[key].startswith("/elsewhere/d/"), key


def test_stabiliser_multi_select(tmp_path):
    assert active_stabilisers(compose(["stabiliser=[]"], root=tmp_path)) == []
    assert active_stabilisers(compose(["stabiliser=[ema,es_clip]"], root=tmp_path)) == [
        "ema", "es_clip"]


def test_unknown_option_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigCompositionException, match="expert"):
        compose(["expert=nonexistent"], root=tmp_path)
    with pytest.raises(ConfigCompositionException, match="no_such_key"):
        compose(["env.no_such_key=1"], root=tmp_path)


@pytest.mark.parametrize("override,field", [
    ("env.width=-5", "env.width"),
    ("env.prey_speed=0", "env.prey_speed"),
    ("expert.n_predators=2", "expert.n_predators"),
    ("windows.length=1", "windows.length"),
    ("expert.n_prey=1", "expert.n_prey"),
])
def test_impossible_values_name_the_field(override, field, tmp_path):
    cfg = compose([override], root=tmp_path)
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        validate_config(cfg)
