"""Trajectory augmentations on state tensors, thesis §4.2.2.1 and §4.5.

All act on the *state* channels ``x [B, T, A, N, F]`` (the action channel is never part
of ``x`` here) with the neighbour mask ``[B, T, A, N]``; the predator ``flag`` channel
(``flag_channel``, None when the role has none) is never changed, and masked neighbours
keep all-zero features.

* :func:`add_state_noise`: additive Gaussian noise (VICReg views; the critics' decaying
  input noise, §4.5 "Discriminator Noise");
* :func:`neighbour_dropout`: each neighbour of each focal agent is removed (masked) for
  the whole window with probability ``p`` (10 % in §4.2.2.1);
* :func:`feature_dropout`: each state channel of each focal agent is zeroed for all its
  neighbours and frames with probability ``p`` (5 %);
* :func:`augment_view`: the three in sequence (one VICReg view).

``encoder.augment.protect_relations`` (issue 12, default false = the thesis): the rows
given by :func:`protected_rows` are never dropped by :func:`neighbour_dropout` nor zeroed
by :func:`feature_dropout` (noise still applies), so the VICReg invariance loss cannot
teach the encoder to ignore the relation pursuit and escape depend on: the predator row of
every prey (row 0, ``ppgail.data.features``) and, for the predator, the
``encoder.augment.protect_k`` nearest present prey at any frame of the window. Prey-only
scenes have nothing to protect. The random draws are the same with and without protection.
"""

from __future__ import annotations

import torch


def _state_channels(f: int, flag_channel: int | None, device) -> torch.Tensor:
    keep = torch.ones(f, dtype=torch.bool, device=device)
    if flag_channel is not None:
        keep[flag_channel] = False
    return keep


def add_state_noise(
    x: torch.Tensor,
    std: float,
    mask: torch.Tensor | None = None,
    flag_channel: int | None = None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """``x + std * eps`` on the non-flag channels of present neighbours (a new tensor)."""
    if std <= 0:
        return x
    noise = torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype) * std
    sel = _state_channels(x.shape[-1], flag_channel, x.device).to(x.dtype)
    noise = noise * sel
    if mask is not None:
        noise = noise * mask[..., None].to(x.dtype)
    return x + noise


def protected_rows(x: torch.Tensor, mask: torch.Tensor, role: str, n_predators: int,
                   k: int = 1) -> torch.Tensor | None:
    """Rows ``[B, 1, A, N]`` that augmentation must keep (module docstring), or None for
    prey-only prey. ``x [B, T, A, N, F]`` state channels (prey: flag, dx, dy, ...;
    predator: dx, dy, ...)."""
    if role == "prey":
        if not n_predators:
            return None
        out = torch.zeros(mask.shape[0], 1, *mask.shape[2:], dtype=torch.bool, device=mask.device)
        out[..., 0] = True
        return out
    if role != "predator":
        raise ValueError(f"role must be 'predator' or 'prey', got {role!r}")
    if int(k) < 1:
        raise ValueError(f"encoder.augment.protect_k must be >= 1, got {k}")
    rng = torch.hypot(x[..., 0], x[..., 1]).masked_fill(~mask, float("inf"))  # [B, T, A, N]
    kk = min(int(k), rng.shape[-1])
    near = rng.topk(kk, dim=-1, largest=False).indices
    hit = torch.zeros_like(mask).scatter_(-1, near, True) & mask
    return hit.any(dim=1, keepdim=True)


def neighbour_dropout(
    x: torch.Tensor,
    mask: torch.Tensor,
    p: float,
    generator: torch.Generator | None = None,
    protect: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mask each (window, focal, neighbour) with probability ``p`` over all frames, except
    the rows of ``protect [B, 1, A, N]``."""
    if p <= 0:
        return x, mask
    b, _, a, n = mask.shape
    keep = torch.rand(b, 1, a, n, generator=generator, device=mask.device) >= p
    if protect is not None:
        keep = keep | protect
    mask = mask & keep
    return x * mask[..., None].to(x.dtype), mask


def feature_dropout(
    x: torch.Tensor,
    p: float,
    flag_channel: int | None = None,
    generator: torch.Generator | None = None,
    protect: torch.Tensor | None = None,
) -> torch.Tensor:
    """Zero each (window, focal, channel) with probability ``p`` for all neighbours/frames
    except the rows of ``protect [B, 1, A, N]``."""
    if p <= 0:
        return x
    b, _, a, _, f = x.shape
    drop = torch.rand(b, 1, a, 1, f, generator=generator, device=x.device) < p
    drop = drop & _state_channels(f, flag_channel, x.device)
    if protect is not None:
        drop = drop & ~protect[..., None]
    return x.masked_fill(drop, 0.0)


def augment_view(
    x: torch.Tensor,
    mask: torch.Tensor,
    state_noise: float,
    neighbour_p: float,
    feature_p: float,
    flag_channel: int | None = None,
    generator: torch.Generator | None = None,
    protect: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One augmented view ``(x', mask')`` of a batch of windows (§4.2.2.1); ``protect``:
    rows never dropped (:func:`protected_rows`, :func:`protect_from_cfg`)."""
    x, mask = neighbour_dropout(x, mask, neighbour_p, generator, protect)
    x = feature_dropout(x, feature_p, flag_channel, generator, protect)
    x = add_state_noise(x, state_noise, mask, flag_channel, generator)
    return x, mask


def protect_from_cfg(aug_cfg, x: torch.Tensor, mask: torch.Tensor, role: str,
                     n_predators: int) -> torch.Tensor | None:
    """:func:`protected_rows` when ``encoder.augment.protect_relations`` is true, else None."""
    if not bool(aug_cfg.get("protect_relations", False)):
        return None
    return protected_rows(x, mask, role, n_predators, int(aug_cfg.get("protect_k", 1)))
