"""VICReg training of a transition encoder, thesis §4.2.2 (Bardes et al. 2021).

Two augmented views of a batch of expert windows (:func:`ppgail.train.augment.augment_view`:
state noise, neighbour dropout, feature dropout; the flag channel untouched, the action
never seen) go through the same encoder ``Y = f(X)`` (the valid transition vectors
``[z_t, z_{t+1} - z_t]``) and the projector ``Z = h(Y)``; the loss on ``Z, Z'`` is

* invariance: ``mean ||Z - Z'||^2 / d`` (MSE between the views),
* variance: ``mean_j relu(gamma - sqrt(Var(Z_j) + eps))`` for each view (hinge on the
  per-dimension std, target ``gamma = variance_target``),
* covariance: ``sum_{i != j} Cov(Z)_ij^2 / d`` for each view,

weighted ``w_inv * inv + w_var * var + w_cov * cov``. Logged per epoch as
``encoder/<role>/invariance|variance|covariance|loss`` plus ``embedding_std`` (mean
per-dimension std of ``Z``, what the hinge acts on) and ``representation_std`` (of ``Y``)
and ``val_loss``. The projector is discarded afterwards; the encoder is returned frozen.

* :func:`fit_encoder`: one encoder on state tensors (tests, notebooks);
* :func:`train_encoders`: one encoder per role of an expert dataset, saved to
  ``paths.encoder`` (the ``encoder`` stage, and GAIL when the file is missing);
* :func:`load_encoders`: the saved encoders (frozen), checked against the feature layout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tqdm.auto import tqdm

from ppgail.models.encoder import TransitionEncoder, transition_mask
from ppgail.models.mlp import MLP
from ppgail.seeding import build_module
from ppgail.seeding import generator as named_generator
from ppgail.train.augment import augment_view, protect_from_cfg


def vicreg_terms(z1: torch.Tensor, z2: torch.Tensor, variance_target: float = 1.0,
                 eps: float = 1e-4) -> dict[str, torch.Tensor]:
    """The three VICReg terms of two views ``[n, d]`` (``n >= 2``)."""
    if z1.shape != z2.shape or z1.dim() != 2 or z1.shape[0] < 2:
        raise ValueError(f"VICReg needs two [n >= 2, d] views, got {tuple(z1.shape)}, {tuple(z2.shape)}")
    n, d = z1.shape
    inv = torch.mean((z1 - z2) ** 2)
    var = z1.new_zeros(())
    cov = z1.new_zeros(())
    off = ~torch.eye(d, dtype=torch.bool, device=z1.device)
    for z in (z1, z2):
        zc = z - z.mean(dim=0)
        std = torch.sqrt(zc.var(dim=0) + eps)
        var = var + torch.relu(variance_target - std).mean() / 2
        c = (zc.T @ zc) / (n - 1)
        cov = cov + (c[off] ** 2).sum() / d / 2
    return {"invariance": inv, "variance": var, "covariance": cov}


def vicreg_loss(z1: torch.Tensor, z2: torch.Tensor, weights, variance_target: float = 1.0):
    """Weighted VICReg loss and its terms (``weights``: invariance, variance, covariance)."""
    t = vicreg_terms(z1, z2, variance_target)
    loss = (float(weights["invariance"]) * t["invariance"]
            + float(weights["variance"]) * t["variance"]
            + float(weights["covariance"]) * t["covariance"])
    return loss, t


def build_projector(in_dim: int, dims) -> MLP:
    """Projector ``h``: MLP ``in_dim -> dims[:-1] -> dims[-1]`` (ReLU between)."""
    dims = [int(d) for d in dims]
    if not dims:
        raise ValueError("encoder.projector must list at least the output width")
    return MLP(in_dim, dims[:-1], dims[-1])


@dataclass
class VICRegResult:
    encoder: TransitionEncoder
    history: list[dict[str, float]] = field(default_factory=list)

    @property
    def final(self) -> dict[str, float]:
        return self.history[-1] if self.history else {}


def _views_loss(encoder, projector, xb, mb, ab, cfg, flag_channel, generator,
                role: str = "prey", n_predators: int = 0):
    aug = cfg.augment
    # encoder.augment.protect_relations: the predator row of a prey / the nearest-prey rows of
    # the predator are never dropped, so invariance cannot teach the encoder to ignore them
    protect = protect_from_cfg(aug, xb, mb, role, n_predators)
    x1, m1 = augment_view(xb, mb, float(aug.state_noise), float(aug.neighbour_dropout),
                          float(aug.feature_dropout), flag_channel, generator, protect)
    x2, m2 = augment_view(xb, mb, float(aug.state_noise), float(aug.neighbour_dropout),
                          float(aug.feature_dropout), flag_channel, generator, protect)
    valid = transition_mask(ab)
    y1 = encoder(x1, m1)[valid]
    y2 = encoder(x2, m2)[valid]
    if y1.shape[0] < 2:
        return None
    z1, z2 = projector(y1), projector(y2)
    loss, terms = vicreg_loss(z1, z2, cfg.weights, float(cfg.variance_target))
    stats = {k: float(v.detach()) for k, v in terms.items()}
    stats["loss"] = float(loss.detach())
    stats["embedding_std"] = float(z1.detach().std(dim=0).mean())
    stats["representation_std"] = float(y1.detach().std(dim=0).mean())
    return loss, stats


def fit_encoder(
    x: torch.Tensor,
    mask: torch.Tensor,
    agent_mask: torch.Tensor,
    train_idx: torch.Tensor,
    val_idx: torch.Tensor | None,
    cfg,
    flag_channel: int | None = None,
    role: str = "prey",
    tracker=None,
    generator: torch.Generator | None = None,
    progress: bool = True,
    init_generator: torch.Generator | None = None,
    n_predators: int = 0,
) -> VICRegResult:
    """Train a :class:`TransitionEncoder` on state windows with VICReg.

    Args:
        x: ``[B, T, A, N, F]`` *state* channels (no action); ``mask [B, T, A, N]``;
            ``agent_mask [B, T, A]``.
        train_idx, val_idx: window indices of the splits (``val_idx`` may be empty/None).
        cfg: the ``encoder`` config group (embed_dim, z_dim, hidden, projector, epochs,
            batch_size, lr, weights, variance_target, augment).
        flag_channel: index of the predator flag channel (never augmented), or None.
        generator: the batch order and augmentation stream (on ``x``'s device);
            ``init_generator`` (CPU) the initial weights (default: ``generator`` when it is
            a CPU generator). With neither, PyTorch's global RNG initialises the weights.
    """
    if int(cfg.epochs) < 1:
        raise ValueError(f"encoder.epochs = {cfg.epochs}: expected an integer >= 1 (an "
                         "untrained encoder is never returned)")
    if int(cfg.batch_size) < 2:
        raise ValueError(f"encoder.batch_size = {cfg.batch_size}: expected an integer >= 2")
    dev = x.device
    init = init_generator
    if init is None and generator is not None and generator.device.type == "cpu":
        init = generator
    if init is not None:  # initial weights from the named stream, the global RNG untouched
        encoder = build_module(lambda: TransitionEncoder.from_cfg(cfg, x.shape[-1]), init)
        projector = build_module(lambda: build_projector(encoder.out_dim, cfg.projector), init)
    else:
        encoder = TransitionEncoder.from_cfg(cfg, x.shape[-1])
        projector = build_projector(encoder.out_dim, cfg.projector)
    encoder, projector = encoder.to(dev), projector.to(dev)
    opt = torch.optim.Adam([*encoder.parameters(), *projector.parameters()], lr=float(cfg.lr))
    bs = int(cfg.batch_size)
    train_idx = train_idx.to(dev)
    result = VICRegResult(encoder)
    epochs = int(cfg.epochs)
    bar = tqdm(range(epochs), desc=f"VICReg {role}", disable=not progress, leave=False)
    for epoch in bar:
        encoder.train()
        projector.train()
        g_dev = generator.device if generator is not None else torch.device("cpu")
        perm = train_idx[torch.randperm(len(train_idx), generator=generator,
                                        device=g_dev).to(dev)]
        sums: dict[str, float] = {}
        count = 0
        for s in range(0, len(perm), bs):
            b = perm[s:s + bs]
            out = _views_loss(encoder, projector, x[b], mask[b], agent_mask[b], cfg,
                              flag_channel, generator, role=role, n_predators=n_predators)
            if out is None:
                continue
            loss, stats = out
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            for k, v in stats.items():
                sums[k] = sums.get(k, 0.0) + v
            count += 1
        if count == 0:
            raise ValueError(
                f"VICReg ({role}): no batch with >= 2 valid transitions; the training split "
                f"has {len(train_idx)} windows"
            )
        row = {k: v / count for k, v in sums.items()}
        if val_idx is not None and len(val_idx):
            encoder.eval()
            projector.eval()
            with torch.no_grad():
                vb = val_idx.to(dev)
                vals = []
                for s in range(0, len(vb), bs):
                    b = vb[s:s + bs]
                    out = _views_loss(encoder, projector, x[b], mask[b], agent_mask[b], cfg,
                                      flag_channel, generator, role=role, n_predators=n_predators)
                    if out is not None:
                        vals.append(out[1]["loss"])
                if vals:
                    row["val_loss"] = sum(vals) / len(vals)
        row["epoch"] = epoch
        result.history.append(row)
        if tracker is not None:
            tracker.log_metrics({f"encoder/{role}/{k}": v for k, v in row.items() if k != "epoch"},
                                step=epoch)
        bar.set_postfix(loss=f"{row['loss']:.3f}", std=f"{row['embedding_std']:.2f}")
    encoder.freeze()
    return result


class Encoders(dict):
    """``{role: TransitionEncoder}`` (frozen) with the per-role :class:`VICRegResult` in
    ``.results``."""

    results: dict[str, VICRegResult]


def flag_channel(channels) -> int | None:
    """Index of the predator ``flag`` among the state channel names (None if absent)."""
    chans = list(channels)
    return chans.index("flag") if "flag" in chans else None


def train_encoders(cfg, ds, device: torch.device | str | None = None, tracker=None,
                   progress: bool = True, fingerprint: dict | None = None) -> Encoders:
    """VICReg-train one frozen encoder per role of ``ds`` (config group ``encoder``, for
    ``encoder.epochs`` epochs) and save them to ``cfg.paths.encoder``
    (:func:`ppgail.models.checkpoint.save_modules`; ``fingerprint``, by default the one of
    ``cfg``, is stored with them).

    Every draw comes from the named streams ``vicreg/<role>`` (batches, augmentations) and
    ``vicreg/<role>/init`` (weights) of ``cfg.seed``: the global RNG is neither read nor
    reseeded."""
    from ppgail.config import to_container
    from ppgail.models.checkpoint import dataset_meta, feature_layout, save_modules

    device = torch.device(device) if device is not None else ds.device
    layout = feature_layout(ds)
    out = Encoders()
    out.results = {}
    for role, t in ds.roles.items():
        gen = named_generator(int(cfg.seed), f"vicreg/{role}", device)
        init = named_generator(int(cfg.seed), f"vicreg/{role}/init", "cpu")
        res = fit_encoder(t.x[..., :-1].to(device), t.mask.to(device), t.agent_mask.to(device),
                          ds.split["train"], ds.split.get("val"), cfg.encoder,
                          flag_channel=flag_channel(layout[role]["channels"]), role=role,
                          tracker=tracker, generator=gen, progress=progress,
                          init_generator=init, n_predators=int(ds.n_predators))
        out[role] = res.encoder
        out.results[role] = res
    summary = {r: res.final for r, res in out.results.items()}
    extra = {"vicreg": summary}
    if fingerprint is None:  # the job's own config built it (ppgail.data.fingerprint)
        from ppgail.data.fingerprint import expected

        fingerprint = expected(cfg, "encoder").to_dict()
    extra["fingerprint"] = fingerprint
    save_modules(cfg.paths.encoder, dict(out), to_container(cfg), dataset_meta(ds), extra=extra)
    return out


def load_encoders(path, ds=None, device: torch.device | str | None = None) -> dict[str, TransitionEncoder]:
    """The frozen encoders saved by :func:`train_encoders`; with ``ds`` the feature layout
    of every role must match (:class:`ppgail.models.checkpoint.CheckpointError`)."""
    from ppgail.models.checkpoint import feature_layout, load_modules

    expect = {"layout": feature_layout(ds)} if ds is not None else None
    with torch.random.fork_rng(devices=[]):  # rebuilding runs the default init: keep the
        mods = load_modules(path, expect, device, kind=TransitionEncoder)  # global RNG as is
    return {r: m.freeze() for r, m in mods.items()}
