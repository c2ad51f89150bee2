"""Training stabilisers of thesis §4.5, one small function each.

Each is applied in exactly one place of the GAIL loop (``ppgail.train.gail``), so any subset
can be switched off through the multi-select ``stabiliser`` config group
(``stabiliser=[ema,es_clip]``, ``stabiliser=[]``):

==============  ==================================================  ==========================
stabiliser      function                                            where in the loop
==============  ==================================================  ==========================
``ema``         :func:`make_ema`, :func:`ema_update`                 after both ES steps (l. 14)
``es_clip``     :func:`es_clip`                                      inside ``es.tell`` (l. 12-13)
``disc_noise``  :func:`disc_noise_std`, :func:`add_state_noise`      critic updates (l. 6-11)
``bc_pretrain`` the trainer starts from the BC policies it is given    before the loop (l. 1)
``param_decay`` :func:`param_decay`                                  end of a generation (l. 15)
==============  ==================================================  ==========================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from omegaconf import DictConfig

from ppgail.config import active_stabilisers
from ppgail.train import es as es_mod

KNOWN = ("bc_pretrain", "disc_noise", "ema", "es_clip", "param_decay")


@dataclass
class Stabilisers:
    """The selected stabilisers and their settings (from ``cfg.stabiliser``)."""

    active: tuple[str, ...] = ()
    ema_beta: float = 0.9
    ema_start: int = 10
    ema_every: int = 5
    clip_alpha: float = 0.05
    noise_until_fraction: float = 0.5
    extra: dict = field(default_factory=dict)

    def __contains__(self, name: str) -> bool:
        return name in self.active

    @classmethod
    def from_cfg(cls, cfg: DictConfig) -> Stabilisers:
        names = active_stabilisers(cfg)
        unknown = [n for n in names if n not in KNOWN]
        if unknown:
            raise ValueError(f"unknown stabiliser(s) {unknown} in cfg.stabiliser; expected a subset of {list(KNOWN)}")
        node = cfg.get("stabiliser") or {}
        ema = node.get("ema") or {}
        clip = node.get("es_clip") or {}
        noise = node.get("disc_noise") or {}
        return cls(
            active=tuple(names),
            ema_beta=float(ema.get("beta", 0.9)),
            ema_start=int(ema.get("start", 10)),
            ema_every=int(ema.get("every", 5)),
            clip_alpha=float(clip.get("alpha", 0.05)),
            noise_until_fraction=float(noise.get("until_fraction", 0.5)),
        )


# --- es_clip --------------------------------------------------------------------------------
def es_clip(step: torch.Tensor, theta: torch.Tensor, alpha: float) -> torch.Tensor:
    """Relative ES-step clipping (§4.5): rescale ``step`` so ``||step|| <= alpha * ||theta||``."""
    max_norm = alpha * float(theta.norm())
    norm = float(step.norm())
    if norm > max_norm and norm > 0:
        return step * (max_norm / norm)
    return step


# --- disc_noise -----------------------------------------------------------------------------
def disc_noise_std(base: float, generation: int, num_generations: int, until_fraction: float = 0.5) -> float:
    """Critic input-noise std at ``generation``: ``base`` linearly decayed to 0 at
    ``until_fraction * num_generations`` and 0 afterwards (§4.5, §4.3.1;
    ``ppgail.models.critic.decayed_noise``)."""
    from ppgail.models.critic import decayed_noise

    return decayed_noise(generation, num_generations, base, until_fraction)


# ``add_state_noise`` (Gaussian noise on the state channels of present neighbours, never the
# predator flag) is the VICReg augmentation's; ``disc_noise`` applies it to the critic inputs.
from ppgail.train.augment import add_state_noise  # noqa: E402,F401


# --- ema ------------------------------------------------------------------------------------
def make_ema(model: torch.nn.Module, beta: float):
    """An ema-pytorch ``EMA`` shadow of ``model``; updates are driven by :func:`ema_update`
    (fixed ``beta``, no warm-up schedule), so the EMA is stepped once per update generation."""
    from ema_pytorch import EMA

    return EMA(model, beta=beta, update_after_step=0, update_every=1, include_online_model=False)


def ema_due(generation: int, start: int, every: int) -> bool:
    """Whether generation ``generation`` (0-based, counted after its ES steps) updates the EMA:
    initialised at ``start`` (after the first ``start`` generations), then every ``every``-th."""
    return generation >= start and (generation - start) % every == 0


def ema_update(ema, generation: int, start: int, every: int) -> bool:
    """Algorithm 1 line 14: at ``start`` copy the online weights into the EMA, afterwards
    ``ema <- beta * ema + (1 - beta) * theta`` every ``every`` generations. Returns whether it ran."""
    if not ema_due(generation, start, every):
        return False
    if not bool(ema.initted):
        ema.update()  # first call copies the online model into the shadow
    else:
        ema.update_moving_average(ema.ema_model, ema.model, current_decay=ema.beta)
        ema.step += 1
    return True


def ema_ready(ema) -> bool:
    """Whether the EMA holds weights (it then collects the rollouts, Algorithm 1 line 5)."""
    return ema is not None and bool(ema.initted)


# --- param_decay ----------------------------------------------------------------------------
def param_decay(states: dict, gamma: float) -> dict:
    """Decay ``lr`` and ``sigma`` of every ES state by ``gamma`` (Algorithm 1 line 15)."""
    return {k: es_mod.decay(s, gamma) for k, s in states.items()}
