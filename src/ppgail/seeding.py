"""Named random streams: every random draw in library code takes a ``torch.Generator`` made
here from ``cfg.seed`` and the component's name, so components draw independent streams,
cached stages do not shift each other's draws, and nothing reseeds the global RNG
(DESIGN "Artifacts know where they came from")."""

from __future__ import annotations

import hashlib

import numpy as np
import torch


def derive_seed(seed: int, name: str) -> int:
    """A 63-bit seed from ``seed`` and a component ``name`` (stable across runs and machines)."""
    h = hashlib.sha256(f"{int(seed)}/{name}".encode()).digest()
    return int.from_bytes(h[:8], "little") & ((1 << 63) - 1)


def generator(seed: int, name: str, device: torch.device | str = "cpu") -> torch.Generator:
    """``torch.Generator`` on ``device`` seeded by :func:`derive_seed` of ``(seed, name)``."""
    g = torch.Generator(device=torch.device(device))
    g.manual_seed(derive_seed(seed, name))
    return g


def numpy_rng(seed: int, name: str) -> np.random.Generator:
    """The numpy counterpart of :func:`generator` (for scipy/numpy-only code)."""
    return np.random.default_rng(derive_seed(seed, name))
