"""Latent transition clusters (thesis §5.4, appendix D figures 38-39).

The frozen transition encoder (``ppgail.models.encoder``, §4.2.1) maps each window to one
transition embedding ``[z_t, z_{t+1} - z_t]`` per agent and step. Following Yifan Wu et al.
(2025) as the thesis did, the embeddings of one role are

* reduced with PCA (scree plot: explained variance ratio per component, cumulative line);
* clustered with KMeans and a Gaussian mixture (scikit-learn) in the space of the leading
  components that explain ``var_keep`` (default 90 %) of the variance (at least 2);
* scored with the silhouette coefficient (in [-1, 1]; near 0 = overlapping clusters, the
  thesis' finding), computed on at most ``max_points`` transitions.

**Attack concentration.** With the dataset's attack labels (``ds.attack``, one per window,
copied to its transitions) each cluster gets its attack rate and its share of all attack
transitions. Attacks *concentrate* when one cluster holds at least half of the attack
transitions while its attack rate is at least twice the overall rate (lift >= 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch

from ppgail.analysis.style import use_style


@torch.no_grad()
def transition_embeddings(
    encoder: torch.nn.Module,
    x: torch.Tensor,
    mask: torch.Tensor,
    agent_mask: torch.Tensor,
    batch: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    """Embeddings ``[M, 2z]`` of every transition whose focal agent is present at both ends,
    and the window index ``[M]`` of each; ``x [B, T, A, N, F]`` holds state channels only."""
    hs, ws = [], []
    p0 = next(encoder.parameters())
    for s in range(0, x.shape[0], batch):
        xb = x[s:s + batch].to(p0.device, p0.dtype)
        mb = mask[s:s + batch].to(p0.device)
        h = encoder(xb, mb)  # [b, T-1, A, 2z]
        am = agent_mask[s:s + batch].to(p0.device)
        ok = am[:, :-1] & am[:, 1:]
        hs.append(h[ok].cpu())
        wi = torch.arange(s, s + xb.shape[0], device=p0.device)[:, None, None].expand(ok.shape)
        ws.append(wi[ok].cpu())
    if not hs:
        return np.zeros((0, 0)), np.zeros(0, int)
    return torch.cat(hs).double().numpy(), torch.cat(ws).numpy()


@dataclass
class Clustering:
    """PCA + clusterings of one set of embeddings."""

    explained: np.ndarray  # explained variance ratio of every component
    n_used: int  # components the clusterings ran on
    projected: np.ndarray  # [M, n_used] PCA coordinates
    labels: dict[str, np.ndarray]  # {"kmeans": [M], "gmm": [M]}
    silhouette: dict[str, float]


def cluster_embeddings(
    h: np.ndarray,
    n_clusters: int = 4,
    var_keep: float = 0.9,
    max_points: int = 3000,
    seed: int = 0,
) -> Clustering:
    """PCA, KMeans and Gaussian-mixture clusterings and their silhouette scores."""
    from sklearn.cluster import KMeans
    from sklearn.decomposition import PCA
    from sklearn.metrics import silhouette_score
    from sklearn.mixture import GaussianMixture

    h = np.asarray(h, dtype=float)
    if h.ndim != 2 or h.shape[0] < max(3, n_clusters + 1):
        raise ValueError(
            f"need at least {max(3, n_clusters + 1)} embeddings [M, D] to cluster, got "
            f"{h.shape}"
        )
    pca = PCA(random_state=seed).fit(h)
    ratio = pca.explained_variance_ratio_
    n_used = int(np.searchsorted(np.cumsum(ratio), var_keep) + 1)
    n_used = max(2, min(n_used, h.shape[1]))
    z = pca.transform(h)[:, :n_used]
    labels = {
        "kmeans": KMeans(n_clusters, n_init=4, random_state=seed).fit_predict(z),
        "gmm": GaussianMixture(n_clusters, random_state=seed, reg_covar=1e-5).fit(z).predict(z),
    }
    sil = {}
    for k, lab in labels.items():
        if len(np.unique(lab)) < 2:
            sil[k] = float("nan")
            continue
        sil[k] = float(silhouette_score(z, lab, sample_size=min(max_points, len(z)),
                                        random_state=seed))
    return Clustering(ratio, n_used, z, labels, sil)


def attack_concentration(labels: np.ndarray, attack: np.ndarray) -> tuple[pd.DataFrame, bool]:
    """Per cluster: transitions, attack transitions, attack rate, share of all attacks and
    lift (rate / overall rate); and whether attacks concentrate (module docstring)."""
    labels, attack = np.asarray(labels), np.asarray(attack, bool)
    base = attack.mean() if attack.size else 0.0
    total = max(int(attack.sum()), 1)
    rows = []
    for c in np.unique(labels):
        sel = labels == c
        n_att = int(attack[sel].sum())
        rate = n_att / max(int(sel.sum()), 1)
        rows.append({"cluster": int(c), "n": int(sel.sum()), "attack_n": n_att,
                     "attack_rate": rate, "attack_share": n_att / total,
                     "lift": rate / base if base > 0 else float("nan")})
    tab = pd.DataFrame(rows)
    conc = bool(base > 0 and ((tab.attack_share >= 0.5) & (tab.lift >= 2.0)).any())
    return tab, conc


def _grid(n: int, ncols: int, w: float, h: float):
    import matplotlib.pyplot as plt

    ncols = max(1, min(ncols, n))
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes.flat


def plot_scree(results: dict[str, Clustering], max_components: int = 10, ncols: int = 2):
    """Explained variance ratio per component (bars) and cumulative (line), one panel per
    result (e.g. ``expert / prey``), ``ncols`` panels per row."""
    use_style()
    fig, axes = _grid(len(results), ncols, 5.2, 3.9)
    for ax, (name, res) in zip(axes, results.items(), strict=False):
        r = res.explained[:max_components]
        k = np.arange(1, len(r) + 1)
        ax.bar(k, r, color="#4c72b0", label="per component")
        ax.plot(k, np.cumsum(r), color="#c44e52", marker="o", ms=3.5, label="cumulative")
        ax.axvline(res.n_used + 0.5, color="0.4", ls=":", lw=1, label=f"PCs clustered: {res.n_used}")
        ax.set_ylim(0, 1.02)
        ax.set_xticks(k)
        ax.set_title(name)
        ax.set_xlabel("principal component")
        ax.set_ylabel("explained variance ratio")
        ax.legend(fontsize=8, loc="center right")
    fig.tight_layout()
    return fig


def plot_clusters(results: dict[str, Clustering], attack: dict[str, np.ndarray | None],
                  method: str = "kmeans", max_points: int = 4000, seed: int = 0,
                  ncols: int = 2):
    """PC1 vs PC2 coloured by cluster (``method``), attack transitions ringed in black."""
    import matplotlib.pyplot as plt

    use_style()
    fig, axes = _grid(len(results), ncols, 5.4, 4.8)
    rng = np.random.default_rng(seed)
    for ax, (name, res) in zip(axes, results.items(), strict=False):
        m = res.projected.shape[0]
        pick = rng.permutation(m)[:max_points]
        lab = res.labels[method][pick]
        sc = ax.scatter(res.projected[pick, 0], res.projected[pick, 1], c=lab, cmap="tab10",
                        vmin=0, vmax=9, s=6, alpha=0.6, lw=0)
        handles = [plt.Line2D([], [], marker="o", ls="", color=sc.cmap(sc.norm(c)),
                              label=f"cluster {c}") for c in np.unique(lab)]
        att = attack.get(name)
        if att is not None and np.any(att[pick]):
            a = pick[att[pick]]
            ax.scatter(res.projected[a, 0], res.projected[a, 1], s=16, facecolors="none",
                       edgecolors="k", lw=0.6)
            handles.append(plt.Line2D([], [], marker="o", ls="", mfc="none", mec="k",
                                      label="attack window"))
        ax.legend(handles=handles, fontsize=7.5, loc="best", ncol=2, framealpha=0.85)
        ax.set_title(f"{name}\n{method}, silhouette {res.silhouette[method]:.2f}")
        ax.set_xlabel("PC 1")
        ax.set_ylabel("PC 2")
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------- section
def report(ctx, out, name: str = "gail") -> None:
    """Section "Latent transition clusters (§5.4, appendix D)": PCA + KMeans/GMM of the encoder
    transition embeddings of expert windows and of ``name`` rollouts (skipped without an
    encoder at ``paths.encoder``)."""
    from pathlib import Path

    from ppgail.analysis.report import markdown_table
    from ppgail.sim.rollout import collect, initial_state, roles_of
    from ppgail.train import vicreg

    cfg, ds, device = ctx.cfg, ctx.ds, ctx.device
    path = Path(cfg.paths.encoder)
    if not path.exists():
        out.skipped["clusters"] = f"no encoder at {path} (train it with the encoder stage)"
        return
    encoders = vicreg.load_encoders(path, ds=ds, device=device)
    idx = ctx.windows(int(cfg.evaluate.episodes), "clusters")
    steps = max(int(cfg.evaluate.compare_steps or cfg.train.pert_steps), ds.length)
    col = collect(ctx.arena, ctx.named[name], initial_state(ds, idx, device), steps, ds.length,
                  stride=ds.length, generator=ctx.generator("clusters"))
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
            h, win = transition_embeddings(encoders[role], x, m, am)
            key = f"{src} / {role}"
            try:
                res = cluster_embeddings(h, k, max_points=int(cfg.evaluate.cluster_points),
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
                _, conc = attack_concentration(res.labels["kmeans"], att[win])
                row["attacks_concentrate"] = conc
            rows.append(row)
            out.log({f"eval_final/clusters/{src}/{role}/silhouette_{m_}": res.silhouette[m_]
                     for m_ in ("kmeans", "gmm")})
    if not results:
        return
    tab = pd.DataFrame(rows)
    out.csv(tab, "clusters.csv")
    out.fig(plot_scree(results), "clusters_scree.png")
    out.fig(plot_clusters(results, attack, "kmeans", seed=int(cfg.seed)), "clusters_kmeans.png")
    note = ("Attack windows: none labelled in this dataset." if not bool(ds.attack.any())
            else "`attacks_concentrate`: one KMeans cluster holds >= half of the attack "
                 "transitions at >= twice the base rate.")
    out.section("Latent transition clusters (§5.4, appendix D)",
                "![scree](clusters_scree.png)\n\n![clusters](clusters_kmeans.png)\n\n"
                + markdown_table(tab, ".3f") + "\n\n" + note)
