"""Long-horizon comparison pieces: the video reference (stated truncation), the per-step band,
the feature half-split table, tracks tables; policy loading errors; the label table."""

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch

from ppgail.analysis import long_horizon as lh
from ppgail.data.schema import read_tracks
from ppgail.data.tensors import RoleTensors
from ppgail.metrics import intergroup, labels, swarm
from ppgail.metrics.transition_features import Standardiser
from ppgail.models import checkpoint as ck
from ppgail.models.policy import ModularPolicy


def video_ds(frames=20, length=4, stride=3, agents=3):
    """Windows of one recording cut from a ``frames``-long straight swim (fake ExpertDataset)."""
    t = torch.arange(frames, dtype=torch.float32)
    pos = torch.stack([t[:, None].expand(frames, agents),
                       torch.arange(agents, dtype=torch.float32).expand(frames, agents)], -1)
    starts = list(range(0, frames - length + 1, stride))
    w = torch.stack([pos[s:s + length] for s in starts])
    b = len(starts)
    return SimpleNamespace(
        pos=w, heading=torch.zeros(b, length, agents), present=torch.ones(b, length, agents,
                                                                         dtype=torch.bool),
        recording=torch.zeros(b, dtype=torch.long), start_frame=torch.tensor(starts),
        track_ids=torch.arange(agents).expand(b, agents), length=length, n_windows=b)


def test_video_reference_chains_windows_and_states_truncation():
    ds = video_ds()  # windows start at 0, 3, ..., 15: frames 0..18 reachable from window 0
    idx, st, steps = lh.video_reference(ds, torch.arange(ds.n_windows), horizon=10, n=2)
    assert steps == 10 and st["pos"].shape == (2, 11, 3, 2)
    assert idx.tolist()[:1] == [0]  # the windows that reach furthest come first
    torch.testing.assert_close(st["pos"][0, :, 0, 0], torch.arange(11, dtype=torch.float32))
    idx, st, steps = lh.video_reference(ds, torch.arange(ds.n_windows), horizon=50, n=1)
    assert steps == 18  # truncated to what the tracks provide, and said so by the caller
    short = video_ds(frames=4, length=2, stride=2)  # windows [0, 1] and [2, 3]
    with pytest.raises(lh.HorizonError, match="evaluate.horizon=50"):
        lh.video_reference(short, torch.tensor([1]), horizon=50, n=1)


def test_metric_table_in_band_is_per_step_spread_of_the_reference():
    ref = np.array([[0.0, 10.0], [2.0, 12.0]])  # per-step mean 1, 11; sd 1, 1
    series = {"expert": {"m": ref}, "far": {"m": ref + 5.0}, "mean": {"m": np.array([[1.0, 11.0]])},
              "gaps": {"m": np.array([[np.nan, 11.5]])}}
    tab = lh.metric_table(series).set_index("source")
    assert tab.loc["expert", "in_band"] == 1.0  # |x - mean| = sd: on the edge, inside
    assert tab.loc["far", "in_band"] == 0.0 and tab.loc["mean", "in_band"] == 1.0
    assert tab.loc["gaps", "in_band"] == 1.0 and tab.loc["gaps", "n"] == 1  # NaN not counted
    assert tab.loc["far", "mean"] == pytest.approx(11.0)


def test_metric_table_se_is_over_episodes_not_steps():
    # episode means 1 and 3: sd 2 ** 0.5, se 1; the pooled sd of the steps is another number
    v = np.array([[0.0, 2.0, 1.0], [3.0, 3.0, 3.0]])
    tab = lh.metric_table({"expert": {"m": v}}).set_index("source")
    assert tab.loc["expert", "se"] == pytest.approx(1.0)
    assert tab.loc["expert", "std"] == pytest.approx(v.std())
    # an episode without any value (a NaN series) does not count; one episode gives no se
    gaps = np.array([[1.0, np.nan], [np.nan, np.nan], [3.0, 3.0]])
    tab = lh.metric_table({"expert": {"m": gaps}, "one": {"m": gaps[2:]}}).set_index("source")
    assert tab.loc["expert", "se"] == pytest.approx(1.0)
    assert np.isnan(tab.loc["one", "se"])


def test_feature_table_band_and_far_source():
    g = torch.Generator().manual_seed(0)
    pos = torch.rand(6, 8, 5, 2, generator=g) * 10
    hd = torch.rand(6, 8, 5, generator=g) * 6
    pr = torch.ones(6, 8, 5, dtype=torch.bool)
    st = Standardiser.fit(pos, hd, pr, 1, k=2)
    states = {"expert": {"pos": pos, "heading": hd, "present": pr},
              "copy": {"pos": pos.clone(), "heading": hd.clone(), "present": pr},
              "wide": {"pos": 4 * pos, "heading": hd, "present": pr}}
    tab = lh.feature_table(states, "expert", st, repeats=4, points=500,
                           generator=torch.Generator().manual_seed(1))
    t = tab.set_index(["source", "role", "distance"])
    for role in ("prey", "predator"):
        for d in ("feat_sinkhorn", "feat_energy"):
            # the copy of the reference scores like the reference half vs the other half
            assert t.loc[("copy", role, d), "mean"] == pytest.approx(t.loc[("expert", role, d), "mean"])
            assert t.loc[("wide", role, d), "mean"] > 2 * t.loc[("expert", role, d), "mean"]
            assert t.loc[("wide", role, d), "in_band"] == 0.0
            assert t.loc[("expert", role, d), "repeats"] == 4
    # clouds larger than the points subsampled: the copy gets the reference's draws exactly
    few = lh.feature_table(states, "expert", st, repeats=3, points=20,
                           generator=torch.Generator().manual_seed(1))
    cols = ["role", "distance", "mean", "std"]
    assert few[few.source == "copy"][cols].values.tolist() == few[few.source == "expert"][cols].values.tolist()
    with pytest.raises(ValueError, match="horizon_episodes"):
        lh.feature_table({k: {n: v[:3] for n, v in s.items()} for k, s in states.items()},
                         "expert", st, 2, 100, torch.Generator())


def test_tracks_frame_round_trips_through_the_schema(tmp_path):
    pos = torch.arange(2 * 3 * 2 * 2, dtype=torch.float32).reshape(2, 3, 2, 2)
    present = torch.ones(2, 3, 2, dtype=torch.bool)
    present[1, 2, 1] = False
    st = {"pos": pos, "heading": torch.zeros(2, 3, 2), "present": present}
    ctx = SimpleNamespace(
        ds=SimpleNamespace(scaling={"dt": 0.5, "width": 50.0, "height": 50.0}, meta={},
                           n_predators=1),
        cfg=SimpleNamespace(expert=SimpleNamespace(name="couzin_predator_prey")),
        units="arena units")
    path = lh.write_source_tracks(tmp_path / "gail_best.parquet", st, "gail_best", ctx,
                                  [7, 9], steps=2)
    df, meta = read_tracks(path)
    assert len(df) == 2 * 3 * 2 - 1
    assert sorted(df.recording.unique()) == ["gail_best_000", "gail_best_001"]
    assert meta["recordings"]["gail_best_001"]["source"] == "gail_best"
    assert meta["evaluate"] == {"source": "gail_best", "expert": "couzin_predator_prey",
                                "horizon": 2, "initial_windows": [7, 9]}
    r = df[(df.recording == "gail_best_001") & (df.frame == 1) & (df.track_id == 1)]
    assert (r.x.item(), r.y.item()) == (float(pos[1, 1, 1, 0]), float(pos[1, 1, 1, 1]))
    assert set(df[df.track_id == 0].role) == {"predator"}
    assert isinstance(df, pd.DataFrame)


# --------------------------------------------------------------------------- checkpoints
def fake_ds(n_predators: int):
    chans = {"predator": ("dx", "dy", "vx", "vy", "action"),
             "prey": ("flag", "dx", "dy", "vx", "vy", "action") if n_predators
             else ("dx", "dy", "vx", "vy", "action")}
    roles = ("predator", "prey") if n_predators else ("prey",)
    return SimpleNamespace(
        n_predators=n_predators, n_prey=3,
        roles={r: RoleTensors(torch.zeros(1, 1, 1, 1, len(chans[r])),
                              torch.ones(1, 1, 1, 1, dtype=torch.bool),
                              torch.ones(1, 1, 1, dtype=torch.bool), chans[r]) for r in roles})


def test_checkpoint_for_another_expert_is_refused_naming_both(tmp_path):
    pp = fake_ds(1)
    pols = {r: ModularPolicy(len(pp.roles[r].channels) - 1, (4, 3, 2)) for r in pp.roles}
    path = ck.save_modules(tmp_path / "bc.pt", pols, meta={"layout": ck.feature_layout(pp)})
    loaded, _ = ck.load_policies(path, pp, dataset="dataset pp.pt")
    assert set(loaded) == {"predator", "prey"}
    with pytest.raises(ck.CheckpointError) as e:
        ck.load_policies(path, fake_ds(0), dataset="dataset prey.pt")
    msg = str(e.value)
    assert str(path) in msg and "dataset prey.pt" in msg
    assert "['predator', 'prey']" in msg and "['prey']" in msg
    # same roles, other channels: the layout field and both layouts are named
    other = fake_ds(1)
    other.roles["prey"] = RoleTensors(other.roles["prey"].x, other.roles["prey"].mask,
                                      other.roles["prey"].agent_mask,
                                      ("flag", "dx", "dy", "sx", "sy", "action"))
    with pytest.raises(ck.CheckpointError, match=r"meta.layout.prey.channels.*dataset other.pt"):
        ck.load_policies(path, other, dataset="dataset other.pt")
    # a GAIL payload without a role of the dataset
    state = {"policies": {"prey": pols["prey"].state_dict()},
             "policy_kwargs": {"prey": pols["prey"].init_kwargs()}}
    with pytest.raises(ck.CheckpointError, match=r"no predator policy.*dataset pp.pt"):
        ck.build_policies(state, pp, None, "cpu", "best.pt", "dataset pp.pt")


def test_random_policies_follow_the_generator():
    ref = {"prey": ModularPolicy(4, (4, 3, 2))}
    a = ck.random_policies(ref, torch.Generator().manual_seed(1))
    b = ck.random_policies(ref, torch.Generator().manual_seed(1))
    c = ck.random_policies(ref, torch.Generator().manual_seed(2))
    va = torch.nn.utils.parameters_to_vector(a["prey"].parameters())
    assert torch.equal(va, torch.nn.utils.parameters_to_vector(b["prey"].parameters()))
    assert not torch.equal(va, torch.nn.utils.parameters_to_vector(c["prey"].parameters()))
    assert va.std() > 0
    for lin in [m for m in a["prey"].modules() if isinstance(m, torch.nn.Linear)]:
        bound = lin.in_features ** -0.5  # U(-1/sqrt(fan_in), 1/sqrt(fan_in))
        assert lin.weight.abs().max() <= bound


def test_one_label_table_covers_every_plotted_metric():
    pos = torch.rand(2, 3, 4, 2)
    hd = torch.rand(2, 3, 4)
    names = set(swarm.swarm_metrics(pos, hd, None, 1)) | set(intergroup.SERIES)
    names |= {"feat_sinkhorn", "feat_energy"}
    assert names <= set(labels.LABELS)
    px = labels.metric_labels("px")
    assert px["sparsity"][1] == "mean dist. to centre [px]"
    assert all("{u}" not in y for _, y in px.values())
    assert labels.label("unknown") == ("unknown", "unknown")


def test_role_swaps_take_one_role_from_each_source():
    src = {"gail_last": {"predator": "gP", "prey": "gY"}, "bc": {"predator": "bP", "prey": "bY"}}
    sw = lh.role_swaps(src)
    assert sw == {"bc_predator_gail_prey": {"predator": "bP", "prey": "gY"},
                  "gail_predator_bc_prey": {"predator": "gP", "prey": "bY"}}
    assert lh.role_swaps({"gail_last": {"prey": "gY"}, "bc": {"prey": "bY"}}) == {}   # prey only
    assert lh.role_swaps({"gail_last": src["gail_last"]}) == {}                        # no BC


def test_scalar_bands_are_the_spread_of_expert_halves():
    """Known values: a per-episode scalar whose halves differ by a computable amount."""
    from ppgail.analysis.long_horizon import chase_table, half_split, scalar_bands

    e = 8
    st = {"pos": torch.arange(e, dtype=torch.float64).view(e, 1, 1, 1).expand(e, 2, 1, 2).clone(),
          "heading": torch.zeros(e, 2, 1), "present": torch.ones(e, 2, 1, dtype=torch.bool)}

    def summarise(x):
        return {"m": float(x["pos"][..., 0].mean()), "const": 1.0}

    got = scalar_bands(st, summarise, ["m", "const", "absent"], 5, torch.Generator().manual_seed(3))
    g = torch.Generator().manual_seed(3)
    diffs = []
    for _ in range(5):
        a, b = half_split(e, g)
        diffs.append(abs(float(torch.tensor(a, dtype=torch.float64).mean() - torch.tensor(b, dtype=torch.float64).mean())))
    d = torch.tensor(diffs, dtype=torch.float64)
    assert set(got) == {"m", "const"}                      # a metric summarise lacks is left out
    assert got["m"][0] == pytest.approx(3.5)
    assert got["m"][1] == pytest.approx(float(d.mean() + 2 * d.std()))
    assert got["const"] == (1.0, 0.0)
    far = {"pos": st["pos"] + 10, "heading": st["heading"], "present": st["present"]}
    tab = chase_table({"expert": st, "same": st, "far": far}, {"m": got["m"]}, summarise)
    row = tab.set_index("source").loc
    assert row["same"].ratio == 0 and bool(row["same"].in_band)
    assert row["far"].ratio == pytest.approx(10 / got["m"][1]) and not bool(row["far"].in_band)
    assert "expert" not in set(tab.source)
