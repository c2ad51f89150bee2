"""PIN and AN maps over relative neighbour positions (thesis §6.2, figures 25-27).

The two halves of a modular policy (``ppgail.models.policy``) are evaluated for ONE neighbour
placed on a grid of positions in the focal frame (focal at the origin heading along +x, the
feature frame of eq. 2-3), each output averaged over ``n_dirs`` neighbour velocity directions
spaced uniformly on the circle (``2 pi k / n_dirs``; the neighbour swims at its role's speed):

* **PIN map** -- the turn the focal fish would make if this were its only neighbour:
  ``turn_from_action(squash(mu), max_turn)`` in degrees (the policy's ``policy.squash``), where
  ``mu`` is the PIN's mean action. With a single neighbour the aggregation (eq. 7) gives ``a = mu`` in the
  deterministic mode, so this is exactly the policy's turn, in [-max_turn, +max_turn];
  positive = counter-clockwise (to the focal's left).
* **AN map** -- ``sigmoid(l)`` of the AN logit ``l``. This equals the softmax weight the
  neighbour gets against one reference neighbour of logit 0 (``softmax([l, 0])[0]``), so it
  lies in [0, 1] and is comparable across positions; a single-neighbour softmax would always
  be 1.

Maps exist for the predator (prey neighbours), for the prey among prey (flag 0) and for the
prey-predator one-to-one relation (flag 1, the predator's speed). The heatmaps are drawn with
the focal heading **up**: the horizontal axis is the neighbour's offset to the focal's right,
the vertical axis its offset ahead, both in arena units (pixels for video). A mirror-symmetric
policy gives a mirror-antisymmetric turn map (left-right) and a mirror-symmetric weight map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ppgail.analysis.style import TURN_CMAP, WEIGHT_CMAP, use_style
from ppgail.data.features import turn_from_action


@dataclass
class PolicyMap:
    """``turn_deg`` and ``weight`` ``[n_ahead, n_right]`` over the display grid ``right [n]``
    (offset to the focal's right) x ``ahead [n]`` (offset along its heading), arena units."""

    right: np.ndarray
    ahead: np.ndarray
    turn_deg: np.ndarray
    weight: np.ndarray
    max_turn_deg: float


def map_features(
    right: torch.Tensor,
    ahead: torch.Tensor,
    n_dirs: int,
    dist_scale: float,
    speed: float,
    flag: float | None,
) -> torch.Tensor:
    """Feature rows ``[n_ahead, n_right, n_dirs, F]`` of one neighbour at every grid point:
    ``(flag?, dx, dy, vx, vy)`` with ``dx = ahead``, ``dy = -right`` (left positive),
    ``(vx, vy) = speed (cos, sin)(2 pi k / n_dirs)`` (``speed`` already divided by max_speed)."""
    if n_dirs < 1:
        raise ValueError(f"n_dirs must be >= 1, got {n_dirs}")
    aa, rr = torch.meshgrid(ahead, right, indexing="ij")
    phi = torch.arange(n_dirs, dtype=right.dtype, device=right.device) * (2 * math.pi / n_dirs)
    shape = (*aa.shape, n_dirs)
    dx = (aa / dist_scale)[..., None].expand(shape)
    dy = (-rr / dist_scale)[..., None].expand(shape)
    vx = (speed * torch.cos(phi)).expand(shape)
    vy = (speed * torch.sin(phi)).expand(shape)
    chans = [dx, dy, vx, vy]
    if flag is not None:
        chans = [torch.full(shape, float(flag), dtype=right.dtype, device=right.device), *chans]
    return torch.stack(chans, dim=-1)


@torch.no_grad()
def policy_map(
    policy: torch.nn.Module,
    extent: float,
    dist_scale: float,
    max_turn: float,
    speed: float = 1.0,
    flag: float | None = None,
    n_grid: int = 41,
    n_dirs: int = 16,
) -> PolicyMap:
    """PIN turn and AN weight maps of ``policy`` (a ``ModularPolicy``) on the square grid
    ``[-extent, extent]^2`` (arena units) -- see the module docstring.

    ``speed`` is the neighbour's speed divided by the features' max speed; ``flag`` is the
    prey's predator flag (0 prey, 1 predator) or None for 4-channel inputs.
    """
    need = 4 if flag is None else 5
    if policy.in_features != need:
        raise ValueError(
            f"policy takes {policy.in_features} input channels but the map builds {need} "
            f"({'no flag' if flag is None else 'flag, dx, dy, vx, vy'}); pass flag=None for "
            "predator / prey-only policies and flag=0 or 1 for prey with a predator"
        )
    if extent <= 0 or n_grid < 2:
        raise ValueError(f"need extent > 0 and n_grid >= 2, got {extent}, {n_grid}")
    p0 = next(policy.parameters())
    grid = torch.linspace(-extent, extent, n_grid, dtype=p0.dtype, device=p0.device)
    x = map_features(grid, grid, n_dirs, dist_scale, speed, flag)
    x = policy.net_input(x, None)  # what PIN and AN see (policy.inputs)
    mu = policy.pin(x)[..., 0]
    logit = policy.an(x)[..., 0]
    turn = torch.rad2deg(turn_from_action(policy.squash_action(mu), max_turn)).mean(-1)
    weight = torch.sigmoid(logit).mean(-1)
    g = grid.cpu().double().numpy()
    return PolicyMap(g, g, turn.cpu().double().numpy(), weight.cpu().double().numpy(),
                     math.degrees(max_turn))


def _focal_marker(ax, extent: float) -> None:
    """The focal fish at the origin, heading up."""
    from matplotlib.patches import Polygon

    s = 0.06 * extent
    tri = Polygon([[0, 1.2 * s], [-0.55 * s, -0.8 * s], [0.55 * s, -0.8 * s]], closed=True,
                  facecolor="white", edgecolor="black", lw=1.5, zorder=5)
    ax.add_patch(tri)


def _contours(ax, right, ahead, z, unit: str, levels: int = 6) -> None:
    """Labelled contour lines (black with a white halo, readable on dark and light colours;
    negative levels dashed),
    so structure shows even where the colours are nearly flat."""
    from matplotlib import patheffects
    from matplotlib.ticker import MaxNLocator

    if not np.isfinite(z).all() or float(np.ptp(z)) < 1e-9:
        return
    lv = MaxNLocator(levels).tick_values(float(z.min()), float(z.max()))
    lv = lv[(lv > z.min()) & (lv < z.max())]
    if lv.size == 0:
        return
    step = float(np.diff(lv).min()) if lv.size > 1 else float(np.ptp(z))
    digits = max(0, int(-math.floor(math.log10(step))))
    halo = [patheffects.withStroke(linewidth=2.2, foreground="white")]
    cs = ax.contour(right, ahead, z, levels=lv, colors="k", linewidths=0.7)
    cs.set(path_effects=halo)
    labels = ax.clabel(cs, inline=True, fontsize=7.5, fmt=f"%.{digits}f{unit}")
    for t in labels:
        t.set_path_effects(halo)


def plot_policy_map(pm: PolicyMap, title: str, units: str = "arena units"):
    """Two heatmaps: PIN turn (diverging, centred at 0, symmetric limits) and AN weight
    (sequential, [0, 1]), each with labelled contour lines; focal fish at the centre heading
    up."""
    import matplotlib.pyplot as plt

    use_style()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12.5, 5.4))
    ext = (pm.right[0], pm.right[-1], pm.ahead[0], pm.ahead[-1])
    vmax = float(np.nanmax(np.abs(pm.turn_deg))) or 1e-6
    im0 = ax0.imshow(pm.turn_deg, origin="lower", extent=ext, cmap=TURN_CMAP, vmin=-vmax,
                     vmax=vmax, interpolation="nearest", aspect="equal")
    c0 = fig.colorbar(im0, ax=ax0, fraction=0.046, pad=0.04)
    c0.set_label(f"turn [deg]  (+ left, − right; max ±{pm.max_turn_deg:.1f})")
    im1 = ax1.imshow(pm.weight, origin="lower", extent=ext, cmap=WEIGHT_CMAP, vmin=0.0,
                     vmax=1.0, interpolation="nearest", aspect="equal")
    c1 = fig.colorbar(im1, ax=ax1, fraction=0.046, pad=0.04)
    c1.set_label("attention weight sigmoid(logit) [0, 1]")
    for ax, z, unit in ((ax0, pm.turn_deg, "°"), (ax1, pm.weight, "")):
        _contours(ax, pm.right, pm.ahead, z, unit)
    for ax, name in ((ax0, "PIN: turn of the focal fish"), (ax1, "AN: neighbour weight")):
        ax.grid(False)
        _focal_marker(ax, pm.right[-1])
        ax.set_title(name)
        ax.set_xlabel(f"neighbour to the focal's right [{units}]")
        ax.set_ylabel(f"neighbour ahead of the focal [{units}]")
    fig.suptitle(title, fontsize=14, fontweight="bold")
    fig.tight_layout()
    return fig


def role_maps(
    policies, n_predators: int, extent: float, dist_scale: float, max_turn: float,
    prey_speed: float, pred_speed: float, n_grid: int = 41, n_dirs: int = 16,
) -> dict[str, PolicyMap]:
    """The maps of §6.2: ``predator`` (prey neighbours), ``prey`` (prey neighbours, flag 0)
    and ``prey_predator`` (the predator as the neighbour, flag 1); speeds / max_speed."""
    out = {}
    kw = dict(extent=extent, dist_scale=dist_scale, max_turn=max_turn, n_grid=n_grid,
              n_dirs=n_dirs)
    if n_predators:
        out["predator"] = policy_map(policies["predator"], speed=prey_speed, flag=None, **kw)
        out["prey"] = policy_map(policies["prey"], speed=prey_speed, flag=0.0, **kw)
        out["prey_predator"] = policy_map(policies["prey"], speed=pred_speed, flag=1.0, **kw)
    else:
        out["prey"] = policy_map(policies["prey"], speed=prey_speed, flag=None, **kw)
    return out


MAP_TITLES = {
    "predator": "Predator policy: response to one prey",
    "prey": "Prey policy: response to one prey neighbour",
    "prey_predator": "Prey policy: response to the predator (one-to-one)",
}


# ----------------------------------------------------------------------------- section
def report(ctx, out, name: str = "gail") -> None:
    """Section "Policy maps (§6.2)": PIN turn and AN weight maps of the ``name`` policies per
    role (and prey-predator), on ``evaluate.map_grid`` points over ``evaluate.map_extent``."""
    cfg, ds = ctx.cfg, ctx.ds
    sc = ds.scaling
    extent = cfg.evaluate.map_extent or 0.25 * min(sc["width"], sc["height"])
    maps = role_maps(
        ctx.named[name], int(ds.n_predators), float(extent), sc["dist_scale"], sc["max_turn"],
        sc["prey_speed"] / sc["max_speed"], sc["pred_speed"] / sc["max_speed"],
        int(cfg.evaluate.map_grid), int(cfg.evaluate.map_dirs))
    links = []
    for key, pm in maps.items():
        fig = plot_policy_map(pm, f"{name.upper()} — {MAP_TITLES[key]}", ctx.units)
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
