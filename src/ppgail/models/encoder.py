"""Transition encoder of one role, thesis §4.2.1 (trained with VICReg, §4.2.2).

Three levels, on the *state* channels only (no action channel):

1. neighbour level: an attention MLP gives one logit per neighbour, an embedding MLP maps
   each neighbour's features to ``embed_dim``; the softmax over the present neighbours
   (masked neighbours get exactly zero weight) pools them to one vector per agent
   ``[B, T, A, embed_dim]``;
2. agent level: an MLP maps the pooled vector to the latent agent state ``z_t``
   ``[B, T, A, z_dim]``;
3. transition level: ``[z_t, z_{t+1} - z_t]`` for ``t = 0..T-2`` -> ``[B, T-1, A, 2 z_dim]``,
   the critic's input (§4.3.1).

Absent focal agents: an agent with no present neighbour pools to the zero vector (never
NaN). With ``agent_mask`` given, the transition features of every transition whose start
or end frame lacks the focal agent are set to zero; :func:`transition_mask` gives the
matching ``[B, T-1, A]`` validity mask for losses and critics.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from ppgail.models.mlp import MLP


def transition_mask(agent_mask: torch.Tensor) -> torch.Tensor:
    """``[B, T, A]`` focal presence -> ``[B, T-1, A]``: both ends of the transition present."""
    return agent_mask[:, :-1] & agent_mask[:, 1:]


class TransitionEncoder(nn.Module):
    """Neighbour attention pooling -> agent MLP -> transition features (§4.2.1).

    Args:
        in_features: number of state channels (4 or 5; the action channel excluded).
        embed_dim: neighbour-embedding width (pooled vector per agent).
        z_dim: latent agent state width ``z``; the output has ``2 z`` features.
        hidden: hidden width of the attention, embedding and agent MLPs.
    """

    def __init__(self, in_features: int, embed_dim: int = 32, z_dim: int = 16, hidden: int = 64):
        super().__init__()
        self.in_features = int(in_features)
        self.embed_dim = int(embed_dim)
        self.z_dim = int(z_dim)
        self.hidden = int(hidden)
        self.attn = MLP(self.in_features, (self.hidden,), 1)
        self.embed = MLP(self.in_features, (self.hidden,), self.embed_dim)
        self.agent = MLP(self.embed_dim, (self.hidden,), self.z_dim)
        self.chunk_rows = 16384  # neighbour rows per checkpointed chunk in training (pool)
        self.infer_rows = 32768  # neighbour rows per chunk without autograd on CPU (pool)

    @property
    def out_dim(self) -> int:
        return 2 * self.z_dim

    def init_kwargs(self) -> dict:
        return {"in_features": self.in_features, "embed_dim": self.embed_dim,
                "z_dim": self.z_dim, "hidden": self.hidden}

    @classmethod
    def from_cfg(cls, enc_cfg, in_features: int) -> TransitionEncoder:
        return cls(in_features, int(enc_cfg.embed_dim), int(enc_cfg.z_dim), int(enc_cfg.hidden))

    def _check(self, x: torch.Tensor, mask: torch.Tensor):
        if x.shape[-1] != self.in_features:
            hint = (" (the action channel must be dropped: pass x[..., :-1])"
                    if x.shape[-1] == self.in_features + 1 else "")
            raise ValueError(
                f"encoder expects {self.in_features} state channels, got x of shape "
                f"{tuple(x.shape)}{hint}"
            )
        if mask.shape != x.shape[:-1] or mask.dtype != torch.bool:
            raise ValueError(
                f"mask must be bool with shape {tuple(x.shape[:-1])}, got {mask.dtype} "
                f"{tuple(mask.shape)}"
            )

    def pool(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Neighbour level: ``x [..., N, F]``, ``mask [..., N]`` -> ``[..., embed_dim]``.

        With autograd and more than ``chunk_rows`` neighbour rows, the leading dimension is
        processed in chunks under activation checkpointing: each chunk's wide hidden
        activations are recomputed in the backward pass instead of stored, so they stay
        in cache (same values and gradients, about 2x less time on CPU for 32 x 32 agents).
        Without autograd (GAIL scoring, evaluation) the rows go in chunks of ``infer_rows``
        too: the hidden activations of a chunk stay in cache instead of streaming through
        memory (the first layer has only 4-5 inputs, so it is bound by writing its output;
        3-4x faster on CPU, benchmarks/README.md).
        """
        self._check(x, mask)
        n, f = x.shape[-2], x.shape[-1]
        grad = torch.is_grad_enabled() and any(p.requires_grad for p in self.parameters())
        rows = self.chunk_rows if grad else self.infer_rows
        if x[..., 0].numel() <= rows or (x.device.type != "cpu" and not grad):
            return self._pool(x, mask)
        per = max(1, rows // max(1, n))  # focal agents per chunk
        xf, mf = x.reshape(-1, n, f), mask.reshape(-1, n)
        chunks = zip(xf.split(per), mf.split(per), strict=True)
        if grad:
            outs = [checkpoint(self._pool, xc, mc, use_reentrant=False) for xc, mc in chunks]
        else:
            outs = [self._pool(xc, mc) for xc, mc in chunks]
        return torch.cat(outs).view(*x.shape[:-2], self.embed_dim)

    def _pool(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        # masked rows -> zero features first (on the narrow input), so whatever they held
        # cannot reach the output; their weight below is exactly zero
        x = x.masked_fill(~mask[..., None], 0.0)
        logits = self.attn(x)[..., 0].masked_fill(~mask, float("-inf"))
        has = mask.any(dim=-1, keepdim=True)
        logits = torch.where(has, logits, torch.zeros((), dtype=logits.dtype, device=x.device))
        w = torch.softmax(logits, dim=-1).masked_fill(~mask, 0.0)
        # sum_n w_n e_n with e_n = W h_n + b (the embedding MLP's last layer is affine):
        # = W (sum_n w_n h_n) + b sum_n w_n, so the widest layer runs once per agent instead
        # of once per neighbour (same value up to rounding; sum_n w_n is 1, or 0 without
        # neighbours). About 4x fewer FLOPs in GAIL scoring and VICReg (benchmarks/README.md).
        *body, last = self.embed.linears
        h = x
        for lin in body:
            h = self.embed.layer(h, lin, relu=True)
        pooled = torch.matmul(w.unsqueeze(-2), h).squeeze(-2)
        return self.embed.layer(pooled, last, relu=False) + (w.sum(-1, keepdim=True) - 1.0) * last.bias

    def states(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Latent agent states ``z``: ``x [..., A, N, F]`` -> ``[..., A, z_dim]``."""
        return self.agent(self.pool(x, mask))

    def forward(
        self,
        x: torch.Tensor,
        mask: torch.Tensor,
        agent_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``x [B, T, A, N, F]``, ``mask [B, T, A, N]`` -> ``[B, T-1, A, 2 z_dim]``."""
        if x.dim() != 5 or x.shape[1] < 2:
            raise ValueError(
                f"encoder input must be [B, T, A, N, F] with T >= 2, got {tuple(x.shape)}"
            )
        z = self.states(x, mask)
        h = torch.cat([z[:, :-1], z[:, 1:] - z[:, :-1]], dim=-1)
        if agent_mask is not None:
            if agent_mask.shape != x.shape[:3]:
                raise ValueError(
                    f"agent_mask must have shape {tuple(x.shape[:3])}, got {tuple(agent_mask.shape)}"
                )
            h = h.masked_fill(~transition_mask(agent_mask)[..., None], 0.0)
        return h

    def freeze(self) -> TransitionEncoder:
        """Frozen for GAIL (§4.2.2): eval mode, no gradients."""
        self.eval()
        for p in self.parameters():
            p.requires_grad_(False)
        return self
