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


def init_module_(module: torch.nn.Module, generator: torch.Generator) -> torch.nn.Module:
    """Re-initialise every ``nn.Linear`` of ``module`` in place exactly as PyTorch's default
    (``kaiming_uniform_(a=sqrt(5))`` weights, ``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` biases)
    but drawing from ``generator``, so building a model does not consume the global RNG.
    A submodule with parameters of another kind raises ``TypeError`` (nothing is left on a
    global-RNG initialisation by accident)."""
    import math

    for name, sub in module.named_modules():
        own = list(sub.parameters(recurse=False))
        if not own:
            continue
        if isinstance(sub, torch.nn.Linear):
            g = generator
            with torch.no_grad():
                torch.nn.init.kaiming_uniform_(sub.weight, a=math.sqrt(5), generator=g)
                if sub.bias is not None:
                    bound = 1.0 / math.sqrt(sub.weight.shape[1]) if sub.weight.shape[1] else 0.0
                    torch.nn.init.uniform_(sub.bias, -bound, bound, generator=g)
        elif isinstance(sub, torch.nn.LayerNorm):
            continue  # ones / zeros: no randomness
        else:
            raise TypeError(f"init_module_: {name or type(module).__name__} "
                            f"({type(sub).__name__}) has parameters this function does not "
                            "initialise")
    return module


def build_module(factory, generator: torch.Generator) -> torch.nn.Module:
    """``factory()`` (a module constructor) with its weights drawn from ``generator``
    (:func:`init_module_`): the constructor's own default initialisation runs inside
    ``torch.random.fork_rng``, so the global RNG is left exactly where it was."""
    with torch.random.fork_rng(devices=[]):
        module = factory()
    return init_module_(module, generator)


def seeded(seed: int, name: str, build):
    """``build()`` under a forked global RNG seeded from ``(seed, name)``: deterministic
    construction (default initialisations inside third-party constructors included) that
    neither depends on nor changes the caller's RNG state."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(derive_seed(seed, name))
        return build()
