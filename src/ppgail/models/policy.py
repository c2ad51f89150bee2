"""Modular policy: pairwise interaction network (PIN) + attention network (AN), thesis §4.1.

For a focal agent with neighbours ``i = 1..N`` (features ``x_i``, eq. 2-4):

* PIN (§4.1.1): ``x_i -> hidden -> (mu_i, s_i)``, ``sigma_i = softplus(s_i) + sigma_min``;
  the per-neighbour action is ``a_i ~ N(mu_i, sigma_i)`` (eq. 6), or ``a_i = mu_i`` in the
  deterministic mode (evaluation, BC).
* AN (§4.1.2): ``x_i -> hidden -> l_i`` (one logit), ``w = softmax(l)`` over the *present*
  neighbours only: a masked neighbour gets exactly zero weight, so neither its features nor
  its (sampled) action can change the result, bit for bit.
* Aggregation (eq. 7): ``a = sum_i a_i w_i / sum_j w_j`` (the softmax already sums to 1),
  then ``action = sigmoid(a)`` in [0, 1] (0.5 = straight on, see
  :func:`ppgail.data.features.turn_from_action`).
* A focal agent with no neighbour at all (every mask entry False, e.g. an absent focal)
  gets ``a = 0``, i.e. action 0.5 (go straight), and all-zero attention; never NaN.
* ``policy.noise`` (issue 12): ``per_neighbour`` is eq. 6-7 above, so the pre-sigmoid
  action is ``N(sum w_i mu_i, sum w_i^2 sigma_i^2)``: a policy focused on one neighbour gets
  up to sqrt(N) times the noise of a uniform one. ``pooled`` draws one Gaussian after the
  pooling, ``N(sum w_i mu_i, (sum w_i sigma_i)^2)``. :meth:`ModularPolicy.distribution` gives
  this Gaussian's ``(loc, scale)`` in either mode (log-probs for PPO, reparameterised
  samples for BPTT; :func:`gaussian`).
* ``policy.squash`` (issue 12): how the pre-squash action ``a`` becomes the action in [0, 1].
  ``sigmoid`` (eq. 7, the thesis) never reaches a bound: a turn at ``env.max_turn`` needs
  ``a = inf``. ``clip`` is ``clamp(0.5 + a / 4, 0, 1)``, the sigmoid's slope at 0 (the two heads
  agree near straight on), reaching the bounds at ``a = +-2``. The Couzin turn is itself a
  desired turn clipped at ``env.max_turn`` (the expert turns at the limit on 52 % of the
  predator's and 81 % of the prey's frames, docs/results.md session 18), so a clipped Gaussian
  is that law's own shape: mass at the bounds plus a density inside. Beyond a bound the action's
  gradient is zero, as at a wall (BC therefore fits the pre-clip value with a censored loss,
  :func:`censored_sq_err`). The Gaussian of :meth:`ModularPolicy.distribution` is the same in
  both heads, so PPO's log-probabilities of ``a`` are unchanged.
* ``policy.inputs`` (issue 12): ``raw`` (the thesis) feeds PIN and AN the state channels of
  eq. 2-4 as they are. ``polar`` appends, per neighbour, ``log r`` and the unit bearing
  ``(dx / r, dy / r)`` of the relative position (``r = |(dx, dy)|`` in the features' own
  distance unit, :func:`polar_channels`). The Couzin rules act on exactly these: zones are
  thresholds on ``r`` and every rule points along a unit vector; with the distances divided by
  the arena diagonal a repulsion zone of 2 units is ``r < 0.03``, a scale at which a ReLU MLP of
  ``(dx, dy)`` hardly resolves the direction ``d / r`` (docs/results.md, session 18). The state
  tensors, the encoder and the critics are unchanged; only the policy's first layers widen.

Two evaluation paths with the same aggregation (:func:`aggregate`):

* ``policy(x, mask)``: the module's own parameters (autograd; BC, evaluation);
* ``policy.population_forward(pin_flat, an_flat, x, mask)``: ``P`` parameter vectors at
  once (ES). Every weight has the population as leading dimension; the input is viewed
  feature-major ``[P, F, R]`` (``R`` = all leading dims x neighbours) and each layer of a
  block of members is one ``torch.bmm`` ``W [p, out, in] @ h [p, in, R]`` plus in-place
  bias and ReLU (:func:`ppgail.models.mlp.batched_mlp`).
  On CPU the population is processed in blocks sized so a block's activations stay in
  the L2 cache (``block_bytes``); this cache blocking is a fixed number of batched calls,
  not a loop over members, and is disabled on CUDA (one block).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from ppgail.config import per_role
from ppgail.models.mlp import MLP, batched_layers, batched_mlp, matmul_flops

SUBMODULES = ("pin", "an")
DEFAULT_BLOCK_BYTES = 4 * 2**20  # working set per cache block on CPU (about L2 x 2)


NOISE_MODES = ("per_neighbour", "pooled")
SQUASH_MODES = ("sigmoid", "clip")
CLIP_SLOPE = 0.25  # sigmoid'(0): policy.squash=clip agrees with the sigmoid near straight on
INPUT_MODES = ("raw", "polar")
POLAR_CHANNELS = 3  # log r, dx / r, dy / r
R_MIN = 1e-4  # floor of r in polar_channels (a normalised distance; 0.007 units in a 50 x 50 arena)


def check_input_mode(mode: str, name: str = "policy.inputs") -> str:
    if mode not in INPUT_MODES:
        raise ValueError(f"{name} must be one of {list(INPUT_MODES)}, got {mode!r}")
    return mode


def polar_channels(x: torch.Tensor, offset: int) -> torch.Tensor:
    """``x [..., F]`` with ``(log r, dx / r, dy / r)`` appended, where ``(dx, dy)`` are the
    channels ``offset, offset + 1`` (eq. 2) and ``r`` is floored at :data:`R_MIN`."""
    d = x[..., offset:offset + 2]
    r = torch.linalg.vector_norm(d, dim=-1, keepdim=True).clamp_min(R_MIN)
    return torch.cat([x, torch.log(r), d / r], dim=-1)


def check_squash_mode(mode: str, name: str = "policy.squash") -> str:
    if mode not in SQUASH_MODES:
        raise ValueError(f"{name} must be one of {list(SQUASH_MODES)}, got {mode!r}")
    return mode


def squash(a: torch.Tensor, mode: str = "sigmoid") -> torch.Tensor:
    """The action in [0, 1] of the pre-squash action ``a`` (``policy.squash``, module docstring):
    ``sigmoid(a)`` or ``clamp(0.5 + a / 4, 0, 1)``."""
    if check_squash_mode(mode) == "sigmoid":
        return torch.sigmoid(a)
    return (0.5 + CLIP_SLOPE * a).clamp(0.0, 1.0)


def unsquash(action: torch.Tensor, mode: str = "sigmoid") -> torch.Tensor:
    """The pre-squash action of an action strictly inside (0, 1) (:func:`squash`'s inverse):
    ``logit(action)`` or ``(action - 0.5) / 0.25``."""
    if check_squash_mode(mode) == "sigmoid":
        return torch.logit(action)
    return (action - 0.5) / CLIP_SLOPE


def censored_sq_err(loc: torch.Tensor, target: torch.Tensor, mode: str) -> torch.Tensor:
    """BC's squared error of the deterministic action ``squash(loc)`` against expert actions
    ``target`` in [0, 1], without a dead zone (``policy.squash=clip``; the sigmoid has none).

    With ``clip`` the error is taken on the pre-clip action ``u = 0.5 + loc / 4``: an expert
    action at a bound (exactly 0 or 1, a Couzin turn clipped at ``env.max_turn``) is met by any
    ``u`` at or beyond it (error 0), and any other ``u`` is pulled towards the target, also from
    beyond the opposite bound, where ``(clamp(u) - target)^2`` has no gradient. Where ``u`` is
    in [0, 1] this equals the action's squared error."""
    if check_squash_mode(mode) == "sigmoid":
        return (torch.sigmoid(loc) - target) ** 2
    u = 0.5 + CLIP_SLOPE * loc
    r = u - target
    r = torch.where(target >= 1.0, r.clamp(max=0.0), torch.where(target <= 0.0, r.clamp(min=0.0), r))
    return r * r


def check_noise_mode(mode: str, name: str = "policy.noise") -> str:
    if mode not in NOISE_MODES:
        raise ValueError(f"{name} must be one of {list(NOISE_MODES)}, got {mode!r}")
    return mode


def attention(logits: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Masked softmax of AN logits ``[..., N]``: absent neighbours get exactly 0, a focal
    without any neighbour gets all-zero weights (never NaN)."""
    if mask is None:
        return torch.softmax(logits, dim=-1)
    absent = ~mask
    has = mask.any(dim=-1, keepdim=True)
    logits = logits.masked_fill(absent, float("-inf"))
    logits = torch.where(has, logits, torch.zeros((), dtype=logits.dtype, device=logits.device))
    return torch.softmax(logits, dim=-1).masked_fill(absent, 0.0)


def gaussian(
    mu: torch.Tensor,
    sigma_raw: torch.Tensor,
    logits: torch.Tensor,
    mask: torch.Tensor | None,
    sigma_min: float,
    noise_mode: str = "per_neighbour",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The Gaussian of the pre-squash action ``a`` of eq. 7: ``(loc [...], scale [...], w)``.

    ``loc = sum_i w_i mu_i`` in both modes. ``per_neighbour`` (eq. 6-7): ``a`` is a weighted
    sum of independent ``N(mu_i, sigma_i)``, so ``scale = sqrt(sum_i w_i^2 sigma_i^2)`` (a
    focused policy gets up to sqrt(N) times the noise of a uniform one). ``pooled``: one
    Gaussian after the pooling, ``scale = sum_i w_i sigma_i`` (equal sigmas give the same
    noise whatever the attention). A focal with no neighbour gets ``loc = 0, scale = 1``
    (a finite placeholder: such rows are never valid transitions).
    """
    check_noise_mode(noise_mode)
    sigma = F.softplus(sigma_raw) + sigma_min
    w = attention(logits, mask)
    loc = (w * mu).sum(dim=-1)
    none = (~mask.any(dim=-1)).to(mu.dtype) if mask is not None else 0.0
    if noise_mode == "per_neighbour":
        scale = torch.sqrt((w * w * sigma * sigma).sum(dim=-1) + none)
    else:
        scale = (w * sigma).sum(dim=-1) + none
    return loc, scale, w


def aggregate(
    mu: torch.Tensor,
    sigma_raw: torch.Tensor,
    logits: torch.Tensor,
    mask: torch.Tensor | None,
    sigma_min: float,
    deterministic: bool = False,
    generator: torch.Generator | None = None,
    noise: torch.Tensor | None = None,
    return_attention: bool = False,
    noise_mode: str = "per_neighbour",
    squash_mode: str = "sigmoid",
):
    """Eq. 6-7: sample the per-neighbour actions, weight by the masked softmax, squash
    (``squash_mode``: :func:`squash`, the sigmoid of eq. 7 by default).

    All inputs are ``[..., N]``. ``noise_mode="per_neighbour"`` (the thesis): ``noise``
    (standard normal, ``[..., N]``) replaces the draw from ``generator`` when given.
    ``noise_mode="pooled"``: ``a = sum_i w_i mu_i + (sum_i w_i sigma_i) eps`` with one
    ``eps`` per focal agent; ``noise`` may be ``[...]`` or ``[..., N]`` (then column 0 is
    used, so callers that draw per-neighbour common random numbers work unchanged).
    Returns ``action [...]`` (and ``attention [..., N]``).
    """
    if noise_mode == "pooled":
        w = attention(logits, mask)
        a = (w * mu).sum(dim=-1)
        if not deterministic:
            sigma = F.softplus(sigma_raw) + sigma_min
            if noise is None:
                noise = torch.randn(a.shape, generator=generator, device=a.device, dtype=a.dtype)
            elif noise.shape == mu.shape:
                noise = noise[..., 0]
            elif noise.shape != a.shape:
                raise ValueError(f"pooled noise must have shape {tuple(a.shape)} or "
                                 f"{tuple(mu.shape)}, got {tuple(noise.shape)}")
            a = a + (w * sigma).sum(dim=-1) * noise
        action = squash(a, squash_mode)
        return (action, w) if return_attention else action
    check_noise_mode(noise_mode)
    if deterministic:
        a_i = mu
    else:
        sigma = F.softplus(sigma_raw) + sigma_min
        if noise is None:
            noise = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        elif noise.shape != mu.shape:
            raise ValueError(f"noise must have shape {tuple(mu.shape)}, got {tuple(noise.shape)}")
        a_i = torch.addcmul(mu, sigma, noise)
    if mask is None:
        w = torch.softmax(logits, dim=-1)
    else:
        w = attention(logits, mask)
        a_i = a_i.masked_fill(~mask, 0.0)
    action = squash((w * a_i).sum(dim=-1), squash_mode)
    return (action, w) if return_attention else action


def role_hidden(policy_cfg, role: str | None) -> tuple[int, ...]:
    """The hidden widths of ``role``'s PIN and AN: ``policy.hidden_by_role[role]`` when it is
    set, else ``policy.hidden`` (also for ``role=None``). The thesis gives both roles the same
    widths (§4.1.2); a role-specific width is an option (docs/training.md)."""
    own = None if role is None else per_role(policy_cfg.get("hidden_by_role") or {}, role, None)
    return tuple(int(h) for h in (own if own is not None else policy_cfg.hidden))


class ModularPolicy(nn.Module):
    """PIN + AN policy of one role (thesis §4.1, fig. 6); see the module docstring.

    Args:
        in_features: 4 (predator, prey-only prey) or 5 (prey with the predator flag).
        hidden: widths of the three hidden layers of PIN and AN (decreasing).
        sigma_min: constant added to ``softplus`` for the Gaussian's standard deviation.
        block_bytes: CPU cache-block size of :meth:`population_forward`.
        noise: ``"per_neighbour"`` (eq. 6-7, the thesis) or ``"pooled"`` (one Gaussian
            after the attention pooling, :func:`gaussian`), in both forward paths.
        inputs: ``"raw"`` (the thesis) or ``"polar"`` (:func:`polar_channels` appended to
            every neighbour row before PIN and AN), in every forward path.
        squash: ``"sigmoid"`` (eq. 7, the thesis) or ``"clip"`` (:func:`squash`), in every
            forward path and in :meth:`squash_action`.
    """

    def __init__(
        self,
        in_features: int,
        hidden: Sequence[int] = (64, 32, 16),
        sigma_min: float = 1e-3,
        block_bytes: int = DEFAULT_BLOCK_BYTES,
        noise: str = "per_neighbour",
        inputs: str = "raw",
        squash: str = "sigmoid",
    ):
        super().__init__()
        self.noise = check_noise_mode(noise)
        self.squash = check_squash_mode(squash)
        self.inputs = check_input_mode(inputs)
        hidden = tuple(int(h) for h in hidden)
        if len(hidden) == 0 or any(h <= 0 for h in hidden):
            raise ValueError(f"policy hidden widths must be positive, got {hidden}")
        if sigma_min <= 0:
            raise ValueError(f"sigma_min must be > 0, got {sigma_min}")
        self.in_features = int(in_features)
        self.hidden = hidden
        self.sigma_min = float(sigma_min)
        self.block_bytes = int(block_bytes)
        if self.inputs == "polar" and self.in_features < 4:
            raise ValueError(f"policy.inputs=polar needs the (dx, dy, vx, vy) channels, "
                             f"got {self.in_features} state channels")
        # (dx, dy) follow the predator flag of a prey row (ppgail.data.features)
        self.xy_offset = self.in_features - 4
        n_in = self.in_features + (POLAR_CHANNELS if self.inputs == "polar" else 0)
        self.pin = MLP(n_in, hidden, 2)
        self.an = MLP(n_in, hidden, 1)

    # -- construction / checkpoint -------------------------------------------------------
    def init_kwargs(self) -> dict:
        """Constructor arguments (stored in checkpoints)."""
        return {"in_features": self.in_features, "hidden": list(self.hidden),
                "sigma_min": self.sigma_min, "block_bytes": self.block_bytes,
                "noise": self.noise, "inputs": self.inputs, "squash": self.squash}

    @classmethod
    def from_cfg(cls, policy_cfg, in_features: int, role: str | None = None) -> ModularPolicy:
        """From the ``policy`` config group (``hidden``, or ``hidden_by_role`` for ``role``,
        :func:`role_hidden`; ``sigma_min``; optional ``block_bytes``, ``noise``, ``inputs``
        and ``squash``)."""
        return cls(
            in_features,
            hidden=role_hidden(policy_cfg, role),
            sigma_min=float(policy_cfg.sigma_min),
            block_bytes=int(policy_cfg.get("block_bytes", DEFAULT_BLOCK_BYTES)),
            noise=check_noise_mode(str(policy_cfg.get("noise", "per_neighbour"))),
            inputs=check_input_mode(str(policy_cfg.get("inputs", "raw"))),
            squash=check_squash_mode(str(policy_cfg.get("squash", "sigmoid"))),
        )

    # -- flat views (ES perturbs PIN and AN separately) -----------------------------------
    def submodule(self, name: str) -> MLP:
        if name not in SUBMODULES:
            raise KeyError(f"policy submodule must be one of {SUBMODULES}, got {name!r}")
        return getattr(self, name)

    def flat_dim(self, name: str) -> int:
        return self.submodule(name).num_flat

    def get_flat(self, name: str) -> torch.Tensor:
        """Flat copy ``[D]`` of submodule ``"pin"`` or ``"an"``."""
        return self.submodule(name).get_flat()

    def set_flat(self, name: str, v: torch.Tensor) -> None:
        """Load a flat vector ``[D]`` into submodule ``"pin"`` or ``"an"``."""
        self.submodule(name).set_flat(v)

    def population_layers(self, name: str, flat: torch.Tensor | None, population: int):
        """Batched layers ``[(W [P, out, in], b [P, out, 1])]`` of a submodule from a flat
        ``[P, D]`` batch, or the module's own parameters broadcast when ``flat`` is None."""
        mod = self.submodule(name)
        if flat is None:
            return mod.population_layers(population)
        if flat.shape[0] != population:
            raise ValueError(
                f"{name}_flat has {flat.shape[0]} population members but x has {population}"
            )
        p0 = next(mod.parameters())
        return batched_layers(flat.to(device=p0.device, dtype=p0.dtype), mod.shapes)

    def matmul_flops(self, rows: int) -> int:
        """Matmul FLOPs of PIN + AN on ``rows`` neighbour rows (benchmark accounting)."""
        return matmul_flops(self.pin.shapes, rows) + matmul_flops(self.an.shapes, rows)

    # -- evaluation -------------------------------------------------------------------
    def _check(self, x: torch.Tensor, mask: torch.Tensor | None, lead: int):
        if x.dim() < 2 + lead or x.shape[-1] != self.in_features:
            raise ValueError(
                f"policy input must be [{'P, ' if lead else ''}..., N, {self.in_features}] "
                f"(state channels only), got {tuple(x.shape)}"
            )
        if mask is not None and mask.shape != x.shape[:-1]:
            raise ValueError(
                f"mask must have shape {tuple(x.shape[:-1])} (x without features), "
                f"got {tuple(mask.shape)}"
            )
        if mask is not None and mask.dtype != torch.bool:
            raise ValueError(f"mask must be bool (True = neighbour present), got {mask.dtype}")

    def net_input(self, x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        """The rows PIN and AN see: the polar channels appended (``inputs=polar``), and a
        masked row all zero, so its content cannot reach the output or the gradients."""
        fill = (lambda t: t.masked_fill(~mask[..., None], 0.0)) if mask is not None else (lambda t: t)
        x = fill(x)  # first, so no NaN of a masked row reaches log r
        return fill(polar_channels(x, self.xy_offset)) if self.inputs == "polar" else x

    def forward(
        self,
        x: torch.Tensor,
        mask: torch.Tensor | None = None,
        deterministic: bool = False,
        generator: torch.Generator | None = None,
        return_attention: bool = False,
        noise: torch.Tensor | None = None,
    ):
        """``x [..., N, F]``, ``mask [..., N]`` -> action ``[...]`` in [0, 1] (, attention)."""
        self._check(x, mask, lead=0)
        x = self.net_input(x, mask)
        pin = self.pin(x)
        logits = self.an(x)[..., 0]
        return aggregate(pin[..., 0], pin[..., 1], logits, mask, self.sigma_min,
                         deterministic, generator, noise, return_attention, self.noise,
                         self.squash)

    def squash_action(self, a: torch.Tensor) -> torch.Tensor:
        """The action in [0, 1] of pre-squash actions ``a`` (this policy's ``squash``)."""
        return squash(a, self.squash)

    def distribution(self, x: torch.Tensor, mask: torch.Tensor | None = None):
        """The Gaussian of the pre-squash action (eq. 7, :func:`gaussian`) from the module's
        own parameters: ``(loc [...], scale [...])``. ``action = squash(loc + scale * eps)``
        has the same law as :meth:`forward` in either noise mode, so ``Normal(loc, scale)``
        gives exact log-probabilities (PPO) and reparameterised samples (BPTT)."""
        self._check(x, mask, lead=0)
        x = self.net_input(x, mask)
        pin = self.pin(x)
        loc, scale, _ = gaussian(pin[..., 0], pin[..., 1], self.an(x)[..., 0], mask,
                                 self.sigma_min, self.noise)
        return loc, scale

    def block_size(self, rows: int, device: torch.device) -> int:
        """Population members per cache block for ``rows`` rows per member."""
        if device.type != "cpu":
            return 1 << 30
        widths = [self.pin.in_features, *self.hidden]
        per_row = max(a + b for a, b in zip(widths[:-1], widths[1:], strict=True)) * 4
        return max(1, self.block_bytes // max(1, rows * per_row))

    def population_forward(
        self,
        pin_flat: torch.Tensor | None,
        an_flat: torch.Tensor | None,
        x: torch.Tensor,
        mask: torch.Tensor | None = None,
        deterministic: bool = False,
        generator: torch.Generator | None = None,
        return_attention: bool = False,
        noise: torch.Tensor | None = None,
        block: int | None = None,
    ):
        """Evaluate ``P`` parameter vectors at once.

        Args:
            pin_flat, an_flat: ``[P, D_pin]``, ``[P, D_an]`` (layout of :meth:`get_flat`),
                or None for the module's own parameters broadcast over ``P``.
            x: ``[P, ..., N, F]`` state features; ``mask``: ``[P, ..., N]`` bool.
            noise: optional standard-normal ``[P, ..., N]`` used instead of a fresh draw.
            block: population members per matmul block (default: :meth:`block_size`).

        Returns:
            action ``[P, ...]`` in [0, 1] (and attention ``[P, ..., N]``).
        """
        self._check(x, mask, lead=1)
        if self.inputs == "polar":
            x = polar_channels(x, self.xy_offset)
        p, feat = x.shape[0], x.shape[-1]
        lead_shape = x.shape[:-1]
        rows = x[0, ..., 0].numel()
        pin_layers = self.population_layers("pin", pin_flat, p)
        an_layers = self.population_layers("an", an_flat, p)
        dtype = pin_layers[0][0].dtype
        xt = x.reshape(p, rows, feat).to(dtype).transpose(1, 2)  # [P, F, R] feature-major view
        step = max(1, int(block if block is not None else self.block_size(rows, x.device)))
        pin_out, an_out = _blocked_mlps(xt, (pin_layers, an_layers), step)
        mu = pin_out[:, 0].view(lead_shape)  # each channel is a contiguous row per member
        sigma_raw = pin_out[:, 1].view(lead_shape)
        logits = an_out[:, 0].view(lead_shape)
        return aggregate(mu, sigma_raw, logits, mask, self.sigma_min, deterministic,
                         generator, noise, return_attention, self.noise, self.squash)


def _blocked_mlps(xt: torch.Tensor, nets, step: int) -> list[torch.Tensor]:
    """Evaluate every net of ``nets`` (batched layers with a leading population axis) on
    ``xt [P, F, R]`` in cache blocks of ``step`` members: all nets of one block run before
    the next block, so the block's input and activations stay in cache. Returns one
    ``[P, out, R]`` tensor per net (written in place block by block without autograd)."""
    p, rows = xt.shape[0], xt.shape[-1]
    if step >= p:
        return [batched_mlp(xt, layers) for layers in nets]
    xs = xt.split(step)  # views, one call
    per_block = [list(zip(*[zip(w.split(step), b.split(step), strict=True) for w, b in layers],
                          strict=True))
                 for layers in nets]  # [net][block] -> layer list
    grad = torch.is_grad_enabled() and (
        xt.requires_grad or any(t.requires_grad for layers in nets for wb in layers for t in wb))
    if grad:  # autograd cannot write into a buffer: concatenate the blocks
        return [torch.cat([batched_mlp(h, lay) for h, lay in zip(xs, blocks, strict=True)])
                for blocks in per_block]
    outs = [xt.new_empty(p, layers[-1][0].shape[1], rows) for layers in nets]
    out_blocks = [o.split(step) for o in outs]
    for k, h in enumerate(xs):
        for n in range(len(nets)):
            batched_mlp(h, per_block[n][k], out=out_blocks[n][k])
    return outs
