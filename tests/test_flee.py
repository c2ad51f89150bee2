"""The flee section: which way a policy turns near the predator / the nearest prey."""

import pytest
import torch

from ppgail.analysis.flee import turn_rates
from ppgail.stages import gail as job


class Rule(torch.nn.Module):
    """Turns away from (``sign=-1``) or toward (``+1``) row 0's lateral offset (prey: the
    predator; channels 1-2), or toward the nearest row (predator; channels 0-1)."""

    def __init__(self, role, sign):
        super().__init__()
        self.role, self.sign = role, sign

    def forward(self, x, m, deterministic=True):
        if self.role == "prey":
            dy = x[..., 0, 2]
        else:
            rng = torch.hypot(x[..., 0], x[..., 1]).masked_fill(~m, float("inf"))
            dy = x[..., 1].gather(-1, rng.argmin(-1, keepdim=True))[..., 0]
        return 0.5 + 0.5 * self.sign * torch.sign(dy)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    from ppgail.config import compose

    cfg = compose(["debug=tiny", "tracker=none", "expert=couzin_predator_prey"],
                  root=tmp_path_factory.mktemp("flee"))
    return job.build(cfg, torch.device("cpu")).ds


def test_rule_policies_score_one_and_zero_and_the_expert_flees(ds):
    pols = {"away": {"prey": Rule("prey", -1), "predator": Rule("predator", 1)},
            "toward": {"prey": Rule("prey", 1), "predator": Rule("predator", -1)}}
    tab = turn_rates(pols, ds, ds.split["val"], radii=(3.0, 8.0)).set_index(["source", "role", "radius"])
    for role in ("prey", "predator"):
        for r in (3.0, 8.0):
            assert tab.loc[("away", role, r), "frames"] > 0
            assert tab.loc[("away", role, r), "share"] == pytest.approx(1.0, abs=0.02)  # dy == 0 is rare
            assert tab.loc[("toward", role, r), "share"] == pytest.approx(0.0)
    # the Couzin prey turn straight away inside their threat radius 8
    assert tab.loc[("expert", "prey", 8.0), "share"] > 0.7
    # a larger radius holds more frames
    assert tab.loc[("expert", "prey", 8.0), "frames"] > tab.loc[("expert", "prey", 3.0), "frames"]


def test_a_prey_only_expert_is_refused(make_cfg):
    only = job.build(make_cfg("expert=couzin_prey"), torch.device("cpu")).ds
    with pytest.raises(ValueError, match="flee section needs a predator-prey expert"):
        turn_rates({}, only, only.split["val"], (3.0,))


def test_the_figure_has_a_panel_per_role_and_radius_with_the_shares(ds):
    from ppgail.analysis.flee import plot_rates

    pols = {"bc": {"prey": Rule("prey", -1), "predator": Rule("predator", 1)}}
    tab = turn_rates(pols, ds, ds.split["val"], radii=(3.0, 8.0))
    fig = plot_rates(tab)
    assert len(fig.axes) == 4
    for ax in fig.axes:
        heights = sorted(round(p.get_height(), 6) for p in ax.patches)
        assert len(heights) == 2 and heights[-1] == pytest.approx(1.0, abs=0.02)  # the rule policy
