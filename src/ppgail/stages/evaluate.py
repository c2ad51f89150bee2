"""Stage ``evaluate``: evaluation and explanation of trained policies (thesis ch. 6).

    python -m ppgail.stages.evaluate run_id=<MLflow run id of a GAIL run>
    python -m ppgail.stages.evaluate checkpoint=data/gail/<expert>/<run>/best.pt
    python -m ppgail.stages.evaluate expert=video        # latest finished GAIL run of that expert

Which policies (top-level keys, conf/evaluate/default.yaml):

* ``checkpoint=``: a GAIL checkpoint file, or a GAIL run directory (``evaluate.which``:
  ``best.pt`` -- the rollout policies of the generation with the best Sinkhorn band ratio --
  or ``last.pt`` -- the online policies at the end);
* ``run_id=``: the GAIL run's directory comes from its ``run_dir`` tag; if it is not on this
  machine, the ``checkpoints/best.pt`` artifact of the run is downloaded;
* neither: the most recent GAIL run directory of the expert under ``paths.gail`` that holds
  a ``summary.json`` (a finished run).

The policies are rebuilt with the configuration stored in the checkpoint (its ``env``,
``expert``, ``policy``, ``windows`` nodes replace the command line's), evaluated on the expert
dataset of that expert (``paths.tensors``), and every result is written under
``paths.evaluate`` and logged as artifacts (folder ``evaluate/``) and metrics of the GAIL run
(reopened; a checkpoint without a known run gets a new ``evaluate`` run):

* ``compare.png/.csv`` (§6.1 fig. 23-24), metrics ``eval_final/<source>/<metric>_mean|_std|_in_band``;
* ``maps_<role>.png`` (§6.2 fig. 25-27);
* ``prediction_<policy>_<role>.csv/.md``, ``prediction_<role>.png``, ``prediction_fan.png``
  (§6.3, appendix E), metrics ``eval_final/prediction/<policy>/<role>/...``;
* ``leadership.png``, ``leadership_<policy>.mp4`` (§6.4 fig. 31-32);
* ``clusters_scree.png``, ``clusters_<policy-or-expert>.png``, ``clusters.csv`` (§5.4, app. D);
* ``movie.mp4`` (+ ``movie_still.png``): expert vs policy, side by side;
* ``summary.md`` linking all of them.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import hydra
import numpy as np
import pandas as pd
import torch
from omegaconf import DictConfig, OmegaConf

from ppgail.analysis import clusters, compare, leadership, movies, policy_maps, prediction
from ppgail.analysis.style import save_figure
from ppgail.config import CONF_DIR, setup_job
from ppgail.data.schema import atomic_path
from ppgail.sim.arena import Arena, ArenaState
from ppgail.sim.rollout import roles_of

ROLE_NODES = ("env", "expert", "policy", "windows", "encoder", "train")


class EvaluateError(RuntimeError):
    """No checkpoint to evaluate, or one that cannot be used; the message says what to pass."""


@dataclass
class EvaluateResult:
    out_dir: Path
    summary: Path
    checkpoint: Path
    run_id: str | None
    files: list[Path] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)


# ----------------------------------------------------------------------------- locating
def _ckpt_in_dir(d: Path, which: str) -> Path:
    order = [f"{which}.pt"] + [f for f in ("best.pt", "last.pt") if f != f"{which}.pt"]
    for name in order:
        if (d / name).exists():
            return d / name
    raise EvaluateError(f"{d}: no GAIL checkpoint ({' or '.join(order)}) in this run directory")


def _summary_run_id(d: Path) -> str | None:
    s = d / "summary.json"
    if s.exists():
        try:
            return json.loads(s.read_text()).get("run_id")
        except (OSError, json.JSONDecodeError):
            return None
    return None


def latest_gail_run(gail_dir: Path) -> Path:
    """The most recently finished GAIL run directory (one with ``summary.json``)."""
    done = sorted(gail_dir.glob("*/summary.json"), key=lambda p: p.stat().st_mtime)
    if not done:
        raise EvaluateError(
            f"no finished GAIL run under {gail_dir} (no */summary.json); train one with "
            "`python train.py expert=...`, or pass run_id=<MLflow run id> or checkpoint=<path>"
        )
    return done[-1].parent


def _run_dir_of(cfg: DictConfig, run_id: str) -> Path | None:
    """The ``run_dir`` tag of an MLflow run (None without MLflow or the tag)."""
    if not str(cfg.tracker.get("_target_", "")).endswith("MlflowTracker"):
        return None
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=str(cfg.tracker.uri))
    try:
        run = client.get_run(run_id)
    except Exception as e:  # noqa: BLE001 - any lookup failure: say which id
        raise EvaluateError(f"run_id={run_id}: no such MLflow run in {cfg.tracker.uri} ({e})") from e
    d = run.data.tags.get("run_dir")
    if d and Path(d).exists():
        return Path(d)
    dst = Path(cfg.paths.evaluate) / "downloaded" / run_id
    dst.mkdir(parents=True, exist_ok=True)
    try:
        client.download_artifacts(run_id, "checkpoints/best.pt", str(dst))
    except Exception as e:  # noqa: BLE001
        raise EvaluateError(
            f"run_id={run_id}: its run_dir {d!r} is not on this machine and the run has no "
            f"checkpoints/best.pt artifact ({e})"
        ) from e
    return dst / "checkpoints"


def locate(cfg: DictConfig) -> tuple[Path, str | None]:
    """``(checkpoint file, MLflow run id or None)`` per the module docstring."""
    which = str(cfg.evaluate.which)
    if which not in ("best", "last"):
        raise EvaluateError(f"evaluate.which must be best or last, got {which!r}")
    run_id = cfg.get("run_id")
    if cfg.get("checkpoint"):
        p = Path(str(cfg.checkpoint))
        if not p.exists():
            raise EvaluateError(f"checkpoint={p}: no such file or directory")
        path = _ckpt_in_dir(p, which) if p.is_dir() else p
        return path, run_id or _summary_run_id(path.parent)
    if run_id:
        d = _run_dir_of(cfg, str(run_id))
        if d is None:
            raise EvaluateError(
                f"run_id={run_id} needs tracker=mlflow to find the run; pass checkpoint=<path>"
            )
        return _ckpt_in_dir(d, which), str(run_id)
    d = latest_gail_run(Path(cfg.paths.gail))
    return _ckpt_in_dir(d, which), _summary_run_id(d)


# ----------------------------------------------------------------------------- loading
def read_checkpoint(path: Path, ds=None) -> tuple[dict, dict, dict]:
    """``(state, config, meta)`` of a checkpoint written by ``save_checkpoint``; checked
    against the dataset's feature layout when the checkpoint records one."""
    from ppgail.models.checkpoint import feature_layout, load_checkpoint

    blob = load_checkpoint(path, None)
    if ds is not None and "layout" in (blob.get("meta") or {}):
        blob = load_checkpoint(path, {"layout": feature_layout(ds)})
    return dict(blob.get("state") or {}), dict(blob.get("config") or {}), dict(blob.get("meta") or {})


def build_policies(state: dict, ds, policy_cfg, device, where: str) -> dict:
    """ModularPolicies of every role of the dataset from a checkpoint payload: either
    ``{"modules": {role: module_entry}}`` (``save_modules``, e.g. BC) or ``{"policies":
    {role: state_dict}}`` with ``"policy_kwargs"`` (the GAIL trainer), falling back to the
    ``policy`` config for the constructor."""
    from ppgail.models.checkpoint import build_module
    from ppgail.models.policy import ModularPolicy

    entries = state.get("modules")
    sds = state.get("policies")
    if not isinstance(entries, dict) and not isinstance(sds, dict):
        raise EvaluateError(
            f"{where}: the checkpoint holds neither 'modules' nor 'policies' (keys: {sorted(state)})")
    kwargs = state.get("policy_kwargs") or {}
    have = entries if isinstance(entries, dict) else sds
    out = {}
    for role in roles_of(int(ds.n_predators)):
        if role not in have:
            raise EvaluateError(f"{where}: no {role} policy in the checkpoint (has {sorted(have)})")
        f_in = int(ds.roles[role].x.shape[-1]) - 1
        if isinstance(entries, dict):
            pol = build_module(entries[role])
        else:
            pol = (ModularPolicy(**kwargs[role]) if role in kwargs
                   else ModularPolicy.from_cfg(policy_cfg, f_in))
        if not isinstance(pol, ModularPolicy) or pol.in_features != f_in:
            raise EvaluateError(
                f"{where}: the {role} entry is a {type(pol).__name__} with "
                f"{getattr(pol, 'in_features', '?')} input channels; expected a ModularPolicy "
                f"on the dataset's {f_in} state channels {list(ds.roles[role].channels[:f_in])}"
            )
        if not isinstance(entries, dict):
            pol.load_state_dict(sds[role])
        out[role] = pol.to(device).eval()
    return out


def random_policies(ref: dict, seed: int, device) -> dict:
    """Freshly initialised policies with the architecture of ``ref`` (appendix E baseline)."""
    from ppgail.models.policy import ModularPolicy

    torch.manual_seed(seed)
    return {r: ModularPolicy(**p.init_kwargs()).to(device).eval() for r, p in ref.items()}


def eval_config(cfg: DictConfig, ckpt_config: dict) -> DictConfig:
    """The command line's config with the checkpoint's env/expert/policy/windows/encoder."""
    over = {k: ckpt_config[k] for k in ROLE_NODES if isinstance(ckpt_config.get(k), dict)}
    out = cfg.copy()
    OmegaConf.set_struct(out, False)
    for k, v in over.items():
        out[k] = v  # whole nodes: the checkpoint's expert may have other keys than ours
    return out


def couzin_model(cfg: DictConfig, ds, device):
    """The Couzin baseline: the expert's own Couzin settings, else ``evaluate.couzin``."""
    from ppgail.sim.couzin import CouzinModel

    node = {
        "n_prey": int(ds.n_prey),
        "n_predators": int(ds.n_predators),
        "couzin": OmegaConf.to_container(cfg.expert.couzin if cfg.expert.get("couzin")
                                         else cfg.evaluate.couzin, resolve=True),
        "predator": None,
    }
    if ds.n_predators:
        pred = cfg.expert.get("predator") or cfg.evaluate.predator
        node["predator"] = OmegaConf.to_container(pred, resolve=True)
    return CouzinModel.from_cfg(OmegaConf.create(node), cfg.env, device=device)


# ----------------------------------------------------------------------------- analyses
class Outputs:
    """Collects written files, metrics, summary lines; logs to the tracker as it goes."""

    def __init__(self, out_dir: Path, tracker):
        self.dir, self.tracker = out_dir, tracker
        self.files: list[Path] = []
        self.metrics: dict[str, float] = {}
        self.sections: list[str] = []
        self.skipped: dict[str, str] = {}

    def add(self, *paths: Path) -> None:
        for p in paths:
            self.files.append(Path(p))
            self.tracker.log_artifact(p, artifact_path="evaluate")

    def fig(self, fig, name: str) -> Path:
        p = save_figure(fig, self.dir / name)
        self.add(p)
        return p

    def log(self, metrics: dict[str, float]) -> None:
        m = {k: float(v) for k, v in metrics.items() if np.isfinite(v)}
        self.metrics.update(m)
        self.tracker.log_metrics(m, step=0)

    def section(self, title: str, body: str) -> None:
        self.sections.append(f"## {title}\n\n{body.strip()}\n")


def markdown_table(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    """A DataFrame as a Markdown table (floats formatted with ``floatfmt``)."""
    def cell(v):
        if isinstance(v, (float, np.floating)):
            return "" if not np.isfinite(v) else format(float(v), floatfmt)
        return str(v)

    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def _units(cfg: DictConfig) -> str:
    return "px" if str(cfg.expert.get("source", "")) == "video" else "arena units"


def _pick(ds, n: int, seed: int) -> torch.Tensor:
    idx = ds.split.get("val")
    if idx is None or idx.numel() == 0:
        idx = torch.arange(ds.n_windows)
    g = torch.Generator().manual_seed(seed)
    return idx.cpu()[torch.randperm(idx.numel(), generator=g)[:n]]


def run_compare(cfg, ds, arena, pols: dict, out: Outputs, units: str, device) -> None:
    """§6.1: expert windows vs policy and Couzin rollouts from the same frame-0 states."""
    from ppgail.sim.rollout import initial_state

    idx = _pick(ds, int(cfg.evaluate.episodes), int(cfg.seed))
    e = len(idx)
    steps = int(cfg.evaluate.compare_steps or cfg.train.pert_steps)
    init = initial_state(ds, idx, device)
    g = torch.Generator(device=device).manual_seed(int(cfg.seed))
    npred = int(ds.n_predators)
    series = {"expert": compare.metric_series(ds.pos[idx.to(ds.pos.device)],
                                              ds.heading[idx.to(ds.pos.device)],
                                              ds.present[idx.to(ds.pos.device)], npred)}
    for name, p in pols.items():
        ro = compare.policy_rollout(arena, p, init, steps, g)
        series[name] = compare.metric_series(ro.pos, ro.heading, ro.present, npred)
    try:
        cz = couzin_model(cfg, ds, device)
        ro = compare.couzin_rollout(cz, init, steps, g)
        series["couzin"] = compare.metric_series(ro.pos, ro.heading, ro.present, npred)
    except (ValueError, KeyError, AttributeError) as err:
        out.skipped["couzin baseline"] = str(err)
    # the expert band comes from every expert window, not only the sampled ones
    allx = compare.metric_series(ds.pos, ds.heading, ds.present, npred)
    band = compare.expert_band(allx)
    tab = compare.compare_table(series, band)
    names = compare.metric_names(npred)
    fig = compare.plot_comparison(series, band, names, units,
                                  f"{cfg.expert.name}: swarm"
                                  f"{' and predator' if npred else ''} metrics "
                                  f"({e} initial states, {steps} steps)")
    csv, png = compare.write_comparison(tab, fig, out.dir, "compare")
    out.add(csv, png)
    out.log(compare.table_metrics(tab))
    show = tab.pivot(index="metric", columns="source", values="in_band").reindex(names)
    out.section(
        "Swarm and predator metrics (§6.1)",
        f"![compare](compare.png)\n\nTable: [compare.csv](compare.csv). Fraction of time "
        f"inside the expert band (mean ± std over all {ds.n_windows} expert windows):\n\n"
        + markdown_table(show.reset_index(), ".2f"),
    )


def run_maps(cfg, ds, pols: dict, out: Outputs, units: str, name: str) -> None:
    """§6.2: PIN and AN maps per role (and prey-predator)."""
    sc = ds.scaling
    extent = cfg.evaluate.map_extent or 0.25 * min(sc["width"], sc["height"])
    maps = policy_maps.role_maps(
        pols[name], int(ds.n_predators), float(extent), sc["dist_scale"], sc["max_turn"],
        sc["prey_speed"] / sc["max_speed"], sc["pred_speed"] / sc["max_speed"],
        int(cfg.evaluate.map_grid), int(cfg.evaluate.map_dirs))
    links = []
    for key, pm in maps.items():
        fig = policy_maps.plot_policy_map(pm, f"{name.upper()} — {policy_maps.MAP_TITLES[key]}",
                                          units)
        out.fig(fig, f"maps_{key}.png")
        links.append(f"![maps {key}](maps_{key}.png)")
        out.log({f"eval_final/maps/{key}/turn_abs_mean_deg": float(np.abs(pm.turn_deg).mean()),
                 f"eval_final/maps/{key}/weight_mean": float(pm.weight.mean())})
    out.section(
        "Policy maps (§6.2)",
        "One neighbour on a grid around the focal fish (white triangle, heading up), averaged "
        f"over {cfg.evaluate.map_dirs} neighbour headings. Left: the turn the focal fish makes "
        "(red = left, blue = right). Right: the attention weight sigmoid(logit) = the softmax "
        "weight against a reference neighbour of logit 0.\n\n" + "\n\n".join(links),
    )


def run_prediction(cfg, ds, arena, pols: dict, out: Outputs, units: str, name: str, device):
    """§6.3 / appendix E: MC prediction of the trained policies and of random ones."""
    idx = ds.split.get("val")
    idx = idx if idx is not None and idx.numel() else torch.arange(ds.n_windows)
    w = int(idx[int(cfg.evaluate.mc_window) % idx.numel()])
    n = int(cfg.evaluate.mc_samples)
    g = torch.Generator(device=device).manual_seed(int(cfg.seed) + 7)
    base = random_policies(pols[name], int(cfg.seed) + 1000, device)
    res = {name: prediction.mc_prediction(arena, pols[name], ds.pos[w], ds.heading[w],
                                          ds.present[w], n, g),
           "random": prediction.mc_prediction(arena, base, ds.pos[w], ds.heading[w],
                                              ds.present[w], n, g)}
    tables, md = {}, []
    for pol_name, r in res.items():
        for role in r.pos_err:
            tab = prediction.prediction_table(r.pos_err[role], r.heading_err[role])
            tables[f"{pol_name}_{role}"] = tab
            last = tab.iloc[-1]
            k = f"eval_final/prediction/{pol_name}/{role}"
            out.log({f"{k}/position_error_final": last.position_error_mean,
                     f"{k}/heading_error_final_deg": last.heading_error_mean_deg,
                     f"{k}/position_error_per_step": last.position_error_mean / max(1, last.step),
                     f"{k}/heading_error_per_step_deg":
                         last.heading_error_mean_deg / max(1, last.step)})
            md.append(f"**{pol_name}, {role}** ([csv](prediction_{pol_name}_{role}.csv))\n\n"
                      + prediction.table_markdown(tab, units))
    out.add(*prediction.write_tables(tables, out.dir, units))
    speed = max(ds.scaling["prey_speed"], ds.scaling["pred_speed"]) * ds.scaling["step_size"]
    figs = []
    for role in res[name].pos_err:
        out.fig(prediction.plot_errors(res, role, units, bound_per_step=2 * speed),
                f"prediction_{role}.png")
        figs.append(f"![prediction {role}](prediction_{role}.png)")
    present0 = ds.present[w, 0].cpu().numpy()
    agents = {}
    if ds.n_predators and present0[0]:
        agents["predator"] = 0
    prey = [a for a in range(int(ds.n_predators), ds.n_agents) if present0[a]]
    if prey:
        agents["prey"] = prey[0]
    out.fig(prediction.plot_fan(res, ds.pos[w].cpu().numpy(), ds.heading[w].cpu().numpy(),
                                agents, units), "prediction_fan.png")
    out.section(
        "Monte-Carlo trajectory prediction (§6.3, appendix E)",
        f"Expert window {w} (frame 0 shared), {n} stochastic rollouts over {ds.length - 1} steps; "
        f"errors are mean ± std over rollouts; `random` = freshly initialised policies. Worst "
        f"case: {2 * speed:g} {units} per step.\n\n" + "\n\n".join(figs)
        + "\n\n![fan](prediction_fan.png)\n\n" + "\n\n".join(md),
    )


def run_leadership(cfg, ds, arena, named: dict, out: Outputs, units: str, device) -> None:
    """§6.4: attention graphs and movies for each policy set (GAIL, BC)."""
    from ppgail.sim.rollout import initial_state

    steps = int(cfg.evaluate.leadership_steps)
    w = _pick(ds, 1, int(cfg.seed))
    init = initial_state(ds, w, device)
    g = torch.Generator(device=device).manual_seed(int(cfg.seed) + 3)
    frames, links = {}, []
    power = float(cfg.evaluate.importance_power)
    npred = int(ds.n_predators)
    walls = (ds.scaling["width"], ds.scaling["height"])
    for name, pols in named.items():
        ro = compare.policy_rollout(arena, pols, init, steps, g)
        states = [ArenaState(ro.pos[:, t], ro.heading[:, t], ro.present[:, t])
                  for t in range(ro.pos.shape[1])]
        wts = leadership.stack_attention(pols, arena, states)[:, 0]  # [T, A, A]
        pos, hd = ro.pos[0].cpu().numpy(), ro.heading[0].cpu().numpy()
        pr, wn = ro.present[0].cpu().numpy(), wts.cpu().numpy()
        frames[name] = (pos[-1], hd[-1], wn[-1], pr[-1])
        mp4 = leadership.attention_movie(pos, hd, wn, pr, npred, out.dir / f"leadership_{name}.mp4",
                                         fps=int(cfg.evaluate.fps) // 2 or 1, power=power,
                                         units=units, title=f"{name}:", arena=walls)
        out.add(mp4)
        imp = leadership.importance(wts, "all", npred).cpu().numpy()
        top = imp[:, npred:].max(-1) / np.maximum(imp[:, npred:].sum(-1), 1e-12)
        out.log({f"eval_final/leadership/{name}/leader_share": float(top.mean())})
        links.append(f"[leadership_{name}.mp4](leadership_{name}.mp4) (mean share of the "
                     f"prey importance held by the leader: {top.mean():.2f})")
    out.fig(leadership.plot_attention_graphs(frames, npred, power, units, walls),
            "leadership.png")
    out.section(
        "Leadership (§6.4)",
        f"Last frame of a {steps}-step rollout of each policy set from the same expert state. "
        "Importance = sum of incoming attention weights (sums to the number of focal fish), "
        f"shown as (I / max I)^{power:g} by transparency and size; the leader (most important "
        "prey) is ringed in yellow; edge transparency ~ weight², each fish's strongest edge bold.\n\n![leadership](leadership.png)"
        "\n\n" + "\n\n".join(links),
    )


def run_clusters(cfg, ds, arena, pols: dict, out: Outputs, name: str, device) -> None:
    """§5.4 / appendix D: PCA + KMeans/GMM of encoder transition embeddings."""
    from ppgail.sim.rollout import collect, initial_state
    from ppgail.train import vicreg

    path = Path(cfg.paths.encoder)
    if not path.exists():
        out.skipped["clusters"] = f"no encoder at {path} (train it with the encoder stage)"
        return
    encoders = vicreg.load_encoders(path, ds=ds, device=device)
    idx = _pick(ds, int(cfg.evaluate.episodes), int(cfg.seed))
    steps = max(int(cfg.evaluate.compare_steps or cfg.train.pert_steps), ds.length)
    g = torch.Generator(device=device).manual_seed(int(cfg.seed) + 5)
    col = collect(arena, pols[name], initial_state(ds, idx, device), steps, ds.length,
                  stride=ds.length, generator=g)
    results, attack, rows = {}, {}, []
    k = int(cfg.evaluate.clusters)
    for role in roles_of(int(ds.n_predators)):
        rt = ds.roles[role]
        sources = {
            "expert": (rt.x[..., :-1], rt.mask, rt.agent_mask, ds.attack.cpu().numpy()),
            name: (col.windows[role].x, col.windows[role].mask, col.windows[role].agent_mask,
                   None),
        }
        for src, (x, m, am, att) in sources.items():
            h, win = clusters.transition_embeddings(encoders[role], x, m, am)
            key = f"{src} / {role}"
            try:
                res = clusters.cluster_embeddings(h, k, max_points=int(cfg.evaluate.cluster_points),
                                                  seed=int(cfg.seed))
            except ValueError as err:
                out.skipped[f"clusters {key}"] = str(err)
                continue
            results[key] = res
            attack[key] = att[win] if att is not None else None
            row = {"source": src, "role": role, "transitions": len(h), "pcs_used": res.n_used,
                   "pc1_ratio": float(res.explained[0]),
                   "silhouette_kmeans": res.silhouette["kmeans"],
                   "silhouette_gmm": res.silhouette["gmm"]}
            if att is not None and att[win].any():
                _, conc = clusters.attack_concentration(res.labels["kmeans"], att[win])
                row["attacks_concentrate"] = conc
            rows.append(row)
            out.log({f"eval_final/clusters/{src}/{role}/silhouette_{m_}": res.silhouette[m_]
                     for m_ in ("kmeans", "gmm")})
    if not results:
        return
    tab = pd.DataFrame(rows)
    csv = out.dir / "clusters.csv"
    with atomic_path(csv) as tmp:
        tab.to_csv(tmp, index=False, float_format="%.4g")
    out.add(csv)
    out.fig(clusters.plot_scree(results), "clusters_scree.png")
    out.fig(clusters.plot_clusters(results, attack, "kmeans", seed=int(cfg.seed)),
            "clusters_kmeans.png")
    note = ("Attack windows: none labelled in this dataset." if not bool(ds.attack.any())
            else "`attacks_concentrate`: one KMeans cluster holds >= half of the attack "
                 "transitions at >= twice the base rate.")
    out.section("Latent transition clusters (§5.4, appendix D)",
                "![scree](clusters_scree.png)\n\n![clusters](clusters_kmeans.png)\n\n"
                + markdown_table(tab, ".3f") + "\n\n" + note)


def run_movie(cfg, ds, arena, pols: dict, out: Outputs, name: str, device) -> None:
    """Expert clip vs the policy from the clip's first state, side by side."""
    seq = movies.expert_sequence(ds, int(cfg.evaluate.movie_steps) + 1)
    t = seq["pos"].shape[0]
    init = ArenaState(seq["pos"][:1].to(device).float(), seq["heading"][:1].to(device).float(),
                      seq["present"][:1].to(device))
    g = torch.Generator(device=device).manual_seed(int(cfg.seed) + 11)
    ro = compare.policy_rollout(arena, pols[name], init, t - 1, g)
    panels = {"expert": (seq["pos"].cpu().numpy(), seq["heading"].cpu().numpy(),
                         seq["present"].cpu().numpy()),
              name: (ro.pos[0].cpu().numpy(), ro.heading[0].cpu().numpy(),
                     ro.present[0].cpu().numpy())}
    sc = ds.scaling
    mp4 = movies.side_by_side_movie(panels, int(ds.n_predators), sc["width"], sc["height"],
                                    out.dir / "movie.mp4", fps=int(cfg.evaluate.fps))
    still = movies.movie_still(panels, int(ds.n_predators), sc["width"], sc["height"], t - 1,
                               out.dir / "movie_still.png")
    out.add(mp4, still)
    out.section("Movie", f"[movie.mp4](movie.mp4): {t} frames, expert (left) and {name} (right) "
                "from the same first state; predator = red triangle, prey = blue, fading trails."
                "\n\n![last frame](movie_still.png)")


# ----------------------------------------------------------------------------- the stage
def run(cfg: DictConfig) -> EvaluateResult:
    """Evaluate the located checkpoint (module docstring); returns what was written."""
    from ppgail.data.tensors import load_dataset
    from ppgail.tracking import make_tracker

    device = setup_job(cfg)
    t0 = time.perf_counter()
    ckpt, run_id = locate(cfg)
    _, ckpt_cfg, _ = read_checkpoint(ckpt)
    ecfg = eval_config(cfg, ckpt_cfg)
    ds = load_dataset(ecfg.paths.tensors, device)
    state, _, meta = read_checkpoint(ckpt, ds)
    arena = Arena.from_cfg(ecfg.env, int(ds.n_prey), int(ds.n_predators), device)
    gail = build_policies(state, ds, ecfg.policy, device, str(ckpt))
    named = {"gail": gail}
    skipped = {}
    bc_path = Path(ecfg.paths.bc)
    if bc_path.exists():
        try:
            bstate, _, _ = read_checkpoint(bc_path, ds)
            named["bc"] = build_policies(bstate, ds, ecfg.policy, device, str(bc_path))
        except Exception as err:  # noqa: BLE001 - a broken BC file must not stop the evaluation
            skipped["bc"] = f"{bc_path}: {err}"
    else:
        skipped["bc"] = f"no BC checkpoint at {bc_path}"
    out_dir = Path(ecfg.paths.evaluate)
    out_dir.mkdir(parents=True, exist_ok=True)
    units = _units(ecfg)
    tracker = make_tracker(cfg)
    tags = {"evaluate/checkpoint": str(ckpt)}
    with tracker.start_run(ecfg, stage="evaluate", run_id=run_id, tags=tags):
        run_id = tracker.run_id
        tracker.set_tags(tags)
        out = Outputs(out_dir, tracker)
        out.skipped.update(skipped)
        with torch.no_grad():
            run_compare(ecfg, ds, arena, named, out, units, device)
            run_maps(ecfg, ds, named, out, units, "gail")
            run_prediction(ecfg, ds, arena, named, out, units, "gail", device)
            run_leadership(ecfg, ds, arena, named, out, units, device)
            run_clusters(ecfg, ds, arena, named, out, "gail", device)
            run_movie(ecfg, ds, arena, named, out, "gail", device)
        summary = write_summary(out, ecfg, ckpt, run_id, meta, time.perf_counter() - t0)
        tracker.log_artifact(summary, artifact_path="evaluate")
    print(f"[evaluate] {len(out.files)} files under {out_dir}; summary {summary}")
    return EvaluateResult(out_dir, summary, ckpt, run_id, out.files, out.metrics, out.skipped)


def write_summary(out: Outputs, cfg, ckpt: Path, run_id, meta: dict, seconds: float) -> Path:
    head = [
        f"# Evaluation: {cfg.expert.name}",
        "",
        f"- checkpoint: `{ckpt}` ({meta.get('kind', 'gail')}, generation "
        f"{meta.get('generation', '?')})",
        f"- MLflow run: `{run_id}`" if run_id else "- MLflow run: none (tracker=none)",
        f"- arena {cfg.env.width:g} x {cfg.env.height:g}, max turn "
        f"{math.degrees(float(cfg.env.max_turn)):.1f} deg/step; {seconds:.0f} s",
        "",
    ]
    if out.skipped:
        head += ["Skipped:", ""] + [f"- {k}: {v}" for k, v in out.skipped.items()] + [""]
    path = out.dir / "summary.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(head) + "\n" + "\n".join(out.sections))
    return path


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
