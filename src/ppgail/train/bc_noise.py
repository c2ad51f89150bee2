"""Fit the BC policy's action noise to the expert's (``bc.fit_noise``, issue "Learn the chase").

The thesis' BC (§4.5, :mod:`ppgail.train.bc`) fits the *deterministic* action
``sigmoid(sum_i w_i mu_i)`` by MSE; the noise ``sigma_i = softplus(s_i) + sigma_min`` of eq. 6
gets no target and stays wherever the shared PIN layers happen to put it. Every rollout after
BC samples from that noise (GAIL's rollouts, the long-horizon judge); over 200 steps noisier
prey school more loosely (docs/results.md, session 16).

This fits only the noise. With the mean, the attention and every hidden layer fixed, the
pre-sigmoid action of a focal agent is ``a ~ N(loc, scale)`` (:func:`ppgail.models.policy.gaussian`,
either ``policy.noise`` mode) with ``loc`` fixed and ``scale`` a function of the one output row
of PIN's last layer that makes ``s_i`` (its weights and bias, ``hidden[-1] + 1`` numbers).
That row is set to the maximum-likelihood fit of the expert's actions:

* an expert action ``t`` strictly inside ``(eps, 1 - eps)`` has the density of
  ``logit(t)`` under ``N(loc, scale)`` (the sigmoid's Jacobian does not depend on the
  parameters, so it is left out);
* an action at a bound (the Couzin turn is clipped at ``env.max_turn``, so the expert's actions
  pile up at exactly 0 and 1) is *censored*: its likelihood is the Gaussian's mass beyond
  ``logit(1 - eps)`` (or below ``logit(eps)``), the Tobit model (Tobin 1958).

The mean's row and every other weight are untouched, bit for bit, so the BC's deterministic
actions, and its MSE, stay exactly as fitted. On the Couzin predator-prey expert, whose turns
are at the limit on 81 % of the prey's frames, the fit explains them with noise (scales of
10-40) and the sampled prey turn at random; see docs/training.md before using it.

The fit runs full batch with L-BFGS on ``bc.noise_frames`` focal frames drawn from the
training split, and reports the mean log-likelihood of the validation split before and after
(a fit that would lower it is not applied).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch

from ppgail.models.mlp import MLP
from ppgail.models.policy import ModularPolicy, gaussian, unsquash

# An expert action within EPS of 0 or 1 counts as at the bound (censored): a turn within 2 % of
# env.max_turn. The policy's sigmoid never reaches the bound, so this says how close counts as
# "at the limit" (logit 4.6). On the Couzin predator-prey expert a bound at 1e-4 (logit 9.2)
# fitted mean scales of 38-40, this one 9.5-16.5 (session 16, docs/results.md).
EPS = 0.01


@dataclass
class NoiseFit:
    """What :func:`fit_noise` did: mean validation log-likelihood and mean action scale
    before and after, and the number of frames fitted on."""

    val_ll_before: float
    val_ll_after: float
    scale_before: float
    scale_after: float
    frames: int


def censored_log_likelihood(loc: torch.Tensor, scale: torch.Tensor, target: torch.Tensor,
                            eps: float = EPS, squash: str = "sigmoid") -> torch.Tensor:
    """Per-frame log-likelihood of expert actions ``target`` in [0, 1] under
    ``squash(N(loc, scale))``, censored at the bounds (module docstring); same shape.
    ``squash`` is the policy's ``policy.squash`` (:func:`ppgail.models.policy.unsquash`: the
    logit, or the clip head's linear inverse; both have a constant Jacobian)."""
    hi = unsquash(torch.tensor(1.0 - eps, dtype=loc.dtype, device=loc.device), squash)
    at_hi, at_lo = target >= 1.0 - eps, target <= eps
    z = unsquash(target.clamp(eps, 1.0 - eps), squash)
    inside = torch.distributions.Normal(loc, scale).log_prob(z)
    upper = torch.special.log_ndtr((loc - hi) / scale)   # P(a >= unsquash(1 - eps))
    lower = torch.special.log_ndtr((-hi - loc) / scale)  # P(a <= unsquash(eps)) = P(a <= -hi)
    return torch.where(at_hi, upper, torch.where(at_lo, lower, inside))


@dataclass
class _Frames:
    """Fixed parts of the action law on a set of focal frames (``[F, N, ...]``)."""

    hidden: torch.Tensor  # PIN's last hidden activations per neighbour [F, N, H]
    mu: torch.Tensor      # per-neighbour means [F, N]
    logits: torch.Tensor  # AN logits [F, N]
    mask: torch.Tensor    # present neighbours [F, N]
    target: torch.Tensor  # expert action [F]


def _last_hidden(mlp: MLP, x: torch.Tensor) -> torch.Tensor:
    h = x
    for lin in mlp.linears[:-1]:
        h = MLP.layer(h, lin, relu=True)
    return h


def _frames(policy: ModularPolicy, x, mask, agent_mask, idx, n_frames: int,
            generator: torch.Generator | None, field: str | None = None) -> _Frames:
    """Up to ``n_frames`` focal frames of the windows ``idx``, on the policy's device;
    ``field``: the option named in the error when there is none."""
    from ppgail.train.bc import target_actions  # bc imports this module

    dev = policy.pin.linears[-1].weight.device
    x, mask, agent_mask, idx = x.to(dev), mask.to(dev), agent_mask.to(dev), idx.to(dev)
    target, valid = target_actions(x[idx], mask[idx], agent_mask[idx])
    where = valid.nonzero()  # [K, 3]: window (within idx), frame, agent
    if len(where) > n_frames:
        pick = torch.randperm(len(where), generator=generator)[:n_frames]
        where = where[pick.to(where.device)]
    w, t, a = where.unbind(-1)
    xs = x[idx[w], t, a][..., :-1]  # [F, N, C]
    ms = mask[idx[w], t, a]
    xs = policy.net_input(xs, ms)  # what PIN and AN see (policy.inputs)
    with torch.no_grad():
        hidden = _last_hidden(policy.pin, xs)
        mu = MLP.layer(hidden, policy.pin.linears[-1], relu=False)[..., 0]  # PIN's output, once
        logits = policy.an(xs)[..., 0]
    if field is not None and len(w) == 0:
        raise ValueError(f"{field}: the training split has no present focal agent")
    return _Frames(hidden, mu, logits, ms, target[w, t, a])


def _law(policy: ModularPolicy, f: _Frames, weight: torch.Tensor, bias: torch.Tensor):
    sigma_raw = f.hidden @ weight + bias
    loc, scale, _ = gaussian(f.mu, sigma_raw, f.logits, f.mask, policy.sigma_min, policy.noise)
    return loc, scale


def fit_noise(policy: ModularPolicy, x: torch.Tensor, mask: torch.Tensor, agent_mask: torch.Tensor,
              train_idx: torch.Tensor, val_idx: torch.Tensor | None, n_frames: int = 20000,
              generator: torch.Generator | None = None, max_iter: int = 200,
              eps: float = EPS) -> NoiseFit:
    """Fit the noise row of ``policy`` (in place) to the expert actions (module docstring).

    ``x [B, T, A, N, F+1]`` is the dataset tensor (state channels + action last), as for
    :func:`ppgail.train.bc.fit_bc`. Only ``policy.pin.linears[-1]``'s row 1 changes.
    ``eps``: how near a bound an expert action counts as at it (:data:`EPS`)."""
    if int(n_frames) < 1:
        raise ValueError(f"bc.noise_frames must be an integer >= 1, got {n_frames!r}")
    last = policy.pin.linears[-1]
    train = _frames(policy, x, mask, agent_mask, train_idx, int(n_frames), generator, "bc.fit_noise")
    val = train if val_idx is None or len(val_idx) == 0 else _frames(
        policy, x, mask, agent_mask, val_idx, int(n_frames), generator)
    weight = last.weight[1].detach().clone().requires_grad_(True)
    bias = last.bias[1].detach().clone().requires_grad_(True)

    def val_stats() -> tuple[float, float]:
        with torch.no_grad():
            loc, scale = _law(policy, val, weight, bias)
            return (float(censored_log_likelihood(loc, scale, val.target, eps, policy.squash).mean()),
                    float(scale.mean()))

    ll0, s0 = val_stats()
    opt = torch.optim.LBFGS([weight, bias], lr=1.0, max_iter=int(max_iter),
                            line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad(set_to_none=True)
        loc, scale = _law(policy, train, weight, bias)
        loss = -censored_log_likelihood(loc, scale, train.target, eps, policy.squash).mean()
        loss.backward()
        return loss

    opt.step(closure)
    if not (torch.isfinite(weight).all() and torch.isfinite(bias)):
        raise FloatingPointError("bc.fit_noise: the noise fit diverged (non-finite weights)")
    ll1, s1 = val_stats()
    if ll1 < ll0:  # never leave the policy less likely than BC left it
        return NoiseFit(ll0, ll0, s0, s0, len(train.target))
    with torch.no_grad():
        last.weight[1].copy_(weight)
        last.bias[1].copy_(bias)
    return NoiseFit(ll0, ll1, s0, s1, len(train.target))


def set_scale(policy: ModularPolicy, x: torch.Tensor, mask: torch.Tensor, agent_mask: torch.Tensor,
              idx: torch.Tensor, target: float, n_frames: int = 20000,
              generator: torch.Generator | None = None) -> tuple[float, float]:
    """Set the policy's noise to a chosen level (``train.start_scale``, in place).

    BC leaves the noise row untrained (module docstring), so the noise a GAIL run starts from
    is whatever the shared PIN layers happen to put there. On the Couzin chase with polar
    neighbour rows it ranged over 0.1-1.7 across seeds, and the seeds with a loud predator lost
    the chase (docs/results.md, session 18). This shifts the bias of PIN's noise row by one
    constant, so that the mean pre-sigmoid action scale over ``n_frames`` focal frames of the
    windows ``idx`` equals ``target``. The shift is found with scipy's Brent root finder. The
    mean's row, the attention and every other weight stay bit for bit, and so do the
    deterministic actions. The mean scale rises strictly with the shift (softplus), so the
    root is unique. Returns the mean scale ``(before, after)``."""
    from scipy.optimize import brentq

    target = float(target)
    if not target > 0:
        raise ValueError(f"train.start_scale must be a positive pre-squash scale, got {target!r}")
    last = policy.pin.linears[-1]
    dev = last.weight.device
    f = _frames(policy, x, mask, agent_mask, idx, int(n_frames), generator, "train.start_scale")
    weight, bias0 = last.weight[1].detach(), float(last.bias[1].detach())

    def mean_scale(shift: float) -> float:
        with torch.no_grad():
            return float(_law(policy, f, weight, torch.tensor(bias0 + shift, dtype=weight.dtype,
                                                               device=dev))[1].mean())

    before = mean_scale(0.0)
    lo, hi = -1.0, 1.0
    s_lo, s_hi = mean_scale(lo), mean_scale(hi)
    while s_lo > target and lo > -64:
        lo *= 2
        s_lo = mean_scale(lo)
    while s_hi < target and hi < 64:
        hi *= 2
        s_hi = mean_scale(hi)
    if not s_lo <= target <= s_hi:
        raise ValueError(f"train.start_scale={target:g} is out of this policy's reach: a bias shift of "
                         f"[{lo:g}, {hi:g}] gives mean scales {s_lo:.4g}-{s_hi:.4g} "
                         f"(policy.sigma_min={policy.sigma_min:g} is the floor)")
    shift = brentq(lambda s: mean_scale(s) - target, lo, hi, xtol=1e-10, rtol=1e-12)
    with torch.no_grad():
        last.bias[1] = bias0 + shift
    return before, mean_scale(shift)


def start_scale(policies: dict, ds, spec, seed: int) -> dict[str, tuple[float, float]]:
    """``train.start_scale`` (per role, e.g. ``{predator: 0.5}``): :func:`set_scale` on each
    named role's policy in ``policies`` (in place), on the training split of the dataset ``ds``.
    The GAIL trainer calls it on its starting (BC) policies, and the evaluate stage on a copy of
    BC (its ``bc_start`` source), with the same frames. Returns ``{role: (before, after)}``."""
    from ppgail.seeding import generator

    if spec is None:
        return {}
    if not isinstance(spec, Mapping):
        raise ValueError(f"train.start_scale must be null or per role, e.g. {{predator: 0.5}}, got {spec!r}")
    unknown = sorted(set(spec) - set(policies))
    if unknown:
        raise ValueError(f"train.start_scale names role(s) {unknown}; this expert has {sorted(policies)}")
    out = {}
    for r, target in spec.items():
        if target is None:
            continue
        t = ds.roles[r]
        out[r] = set_scale(policies[r], t.x, t.mask, t.agent_mask, ds.split["train"], float(target),
                           generator=generator(int(seed), f"start_scale/{r}"))
    return out
