"""Fully connected stacks (Linear + ReLU) and their population-batched evaluation.

Every network of the method is such a stack: the PIN and AN of the modular policy
(thesis §4.1.1-4.1.2: three hidden layers of decreasing width, ReLU), the parts of the
transition encoder (§4.2.1), the VICReg projector (§4.2.2) and the critic (§4.3.1).

Flat layout (shared by :meth:`MLP.get_flat`, :func:`batched_layers` and ES): the
parameters in ``nn.Module.parameters()`` order, i.e. per layer the weight as stored by
``nn.Linear`` (``[out, in]`` row-major) followed by its bias ``[out]``. A population of
``P`` parameter vectors is a ``[P, D]`` tensor; :func:`batched_layers` turns it into per-
layer views ``W [P, out, in]`` and ``b [P, out, 1]`` (no copy).

Population evaluation is *feature-major*: activations are ``[p, width, R]`` with the
``R`` rows (worlds x agents x neighbours) contiguous, so every layer is one ``torch.bmm``
``W [p, out, in] @ h [p, in, R]`` whose long dimension R is the matmul's N (the
vectorised, cache-streamed one), followed by an in-place bias add and ReLU on contiguous
rows; the output ``[p, out, R]`` gives each output channel (mu, sigma, logit) as a
contiguous row. Measured on this CPU this is faster than row-major ``[p, R, width]``
(``baddbmm``'s broadcast bias copy and the 2-wide strided outputs were the bottleneck);
see ``benchmarks/README.md``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

Layer = tuple[torch.Tensor, torch.Tensor]  # (W [P, out, in], b [P, out, 1])


def layer_shapes(in_features: int, hidden: Sequence[int], out_features: int) -> list[tuple[int, int]]:
    """``[(in, out), ...]`` of the Linear layers of an MLP."""
    dims = [int(in_features), *(int(h) for h in hidden), int(out_features)]
    return list(zip(dims[:-1], dims[1:], strict=True))


def flat_dim(shapes: Sequence[tuple[int, int]]) -> int:
    """Number of parameters of the layers ``shapes`` (weights and biases)."""
    return sum(i * o + o for i, o in shapes)


def matmul_flops(shapes: Sequence[tuple[int, int]], rows: int) -> int:
    """Multiply-add FLOPs (2 per MAC) of evaluating the layers on ``rows`` input rows."""
    return 2 * int(rows) * sum(i * o for i, o in shapes)


class MLP(nn.Sequential):
    """``in -> hidden[0] -> ... -> hidden[-1] -> out`` with ReLU between layers (none at the end)."""

    def __init__(self, in_features: int, hidden: Sequence[int], out_features: int):
        shapes = layer_shapes(in_features, hidden, out_features)
        mods: list[nn.Module] = []
        for k, (i, o) in enumerate(shapes):
            mods.append(nn.Linear(i, o))
            if k < len(shapes) - 1:
                mods.append(nn.ReLU())  # (forward below applies it in place)
        super().__init__(*mods)
        self.in_features = int(in_features)
        self.hidden = tuple(int(h) for h in hidden)
        self.out_features = int(out_features)
        self.shapes = shapes

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [..., in] -> [..., out]``: per layer one ``mm`` on the rows flattened to 2-D,
        the bias added in place (no broadcast copy as in ``addmm``), ReLU in place."""
        lins = self.linears
        h = x
        for k, lin in enumerate(lins):
            h = self.layer(h, lin, relu=k < len(lins) - 1)
        return h

    @staticmethod
    def layer(x: torch.Tensor, lin: nn.Linear, relu: bool) -> torch.Tensor:
        """One layer of :meth:`forward` on ``x [..., in]`` (``mm`` + in-place bias [+ ReLU])."""
        h = torch.mm(x.reshape(-1, x.shape[-1]), lin.weight.t()).add_(lin.bias)
        if relu:
            h = h.relu_()
        return h.view(*x.shape[:-1], h.shape[-1])

    @property
    def linears(self) -> list[nn.Linear]:
        return [m for m in self if isinstance(m, nn.Linear)]

    @property
    def num_flat(self) -> int:
        return flat_dim(self.shapes)

    def get_flat(self) -> torch.Tensor:
        """The parameters as one flat vector ``[D]`` (a copy, detached)."""
        with torch.no_grad():
            return torch.nn.utils.parameters_to_vector(self.parameters()).detach().clone()

    def set_flat(self, v: torch.Tensor) -> None:
        """Load a flat vector ``[D]`` (see the module docstring for the layout)."""
        if v.dim() != 1 or v.numel() != self.num_flat:
            raise ValueError(
                f"flat parameter vector must have shape [{self.num_flat}] for layers "
                f"{self.shapes}, got {tuple(v.shape)}"
            )
        p0 = next(self.parameters())
        with torch.no_grad():
            torch.nn.utils.vector_to_parameters(v.to(device=p0.device, dtype=p0.dtype), self.parameters())

    def population_layers(self, population: int) -> list[Layer]:
        """The module's own parameters as batched layers broadcast over ``population``
        (expanded views, no copy)."""
        out = []
        for lin in self.linears:
            o, i = lin.weight.shape
            out.append((lin.weight.unsqueeze(0).expand(population, o, i),
                        lin.bias.view(1, o, 1).expand(population, o, 1)))
        return out


def batched_layers(flat: torch.Tensor, shapes: Sequence[tuple[int, int]]) -> list[Layer]:
    """Turn a population of flat vectors ``[P, D]`` into per-layer views.

    Returns ``[(W [P, out, in], b [P, out, 1]), ...]`` (views of ``flat``, no copy).
    """
    if flat.dim() != 2 or flat.shape[1] != flat_dim(shapes):
        raise ValueError(
            f"population parameters must have shape [P, {flat_dim(shapes)}] for layers "
            f"{list(shapes)}, got {tuple(flat.shape)}"
        )
    if flat.stride(-1) != 1:
        flat = flat.contiguous()
    p = flat.shape[0]
    out, off = [], 0
    for i, o in shapes:
        w = flat[:, off:off + i * o].view(p, o, i)
        off += i * o
        b = flat[:, off:off + o].view(p, o, 1)
        off += o
        out.append((w, b))
    return out


def _fused_add_relu_available() -> bool:
    try:
        torch.ops.aten._add_relu_(torch.zeros(1, 1), torch.zeros(1, 1))
        return True
    except (AttributeError, RuntimeError, NotImplementedError):
        return False


_ADD_RELU = _fused_add_relu_available()


def bias_relu_(h: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``h = relu(h + b)`` in place. On CPU without autograd this is ATen's fused
    ``_add_relu_`` (one pass over ``h`` instead of two); elsewhere ``add_`` + ``relu_``."""
    if (_ADD_RELU and h.device.type == "cpu" and not
            (torch.is_grad_enabled() and (h.requires_grad or b.requires_grad))):
        return torch.ops.aten._add_relu_(h, b)
    return h.add_(b).relu_()


def batched_mlp(h: torch.Tensor, layers: Sequence[Layer], out: torch.Tensor | None = None) -> torch.Tensor:
    """Evaluate an MLP for a block of population members at once, feature-major.

    ``h [p, in, R]`` (may be a transposed view), ``layers`` from :func:`batched_layers`
    sliced to the same ``p``; returns ``[p, out, R]`` (written into ``out`` when given).
    One ``bmm`` and one in-place bias add (+ ReLU, fused on CPU) per layer.
    """
    last = len(layers) - 1
    for k, (w, b) in enumerate(layers):
        if k < last:
            h = bias_relu_(torch.bmm(w, h), b)
        elif out is not None:
            h = torch.bmm(w, h, out=out).add_(b)
        else:
            h = torch.bmm(w, h).add_(b)
    return h
