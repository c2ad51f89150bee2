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


def neighbour_dropout(
    x: torch.Tensor,
    mask: torch.Tensor,
    p: float,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mask each (window, focal, neighbour) with probability ``p`` over all frames."""
    if p <= 0:
        return x, mask
    b, _, a, n = mask.shape
    keep = torch.rand(b, 1, a, n, generator=generator, device=mask.device) >= p
    mask = mask & keep
    return x * mask[..., None].to(x.dtype), mask


def feature_dropout(
    x: torch.Tensor,
    p: float,
    flag_channel: int | None = None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Zero each (window, focal, channel) with probability ``p`` for all neighbours/frames."""
    if p <= 0:
        return x
    b, _, a, _, f = x.shape
    drop = torch.rand(b, 1, a, 1, f, generator=generator, device=x.device) < p
    drop = drop & _state_channels(f, flag_channel, x.device)
    return x.masked_fill(drop, 0.0)


def augment_view(
    x: torch.Tensor,
    mask: torch.Tensor,
    state_noise: float,
    neighbour_p: float,
    feature_p: float,
    flag_channel: int | None = None,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One augmented view ``(x', mask')`` of a batch of windows (§4.2.2.1)."""
    x, mask = neighbour_dropout(x, mask, neighbour_p, generator)
    x = feature_dropout(x, feature_p, flag_channel, generator)
    x = add_state_noise(x, state_noise, mask, flag_channel, generator)
    return x, mask
