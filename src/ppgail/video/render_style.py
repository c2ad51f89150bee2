"""The look of a rendered tank (``video.render``) and its randomisation from a style seed.

``Style`` holds every look parameter; its defaults are the project's own look (a light
tank, dark prey, thesis §3.1). ``video.render.style: <int>`` draws a whole new look from that
style seed (:func:`sample_style`), spanning what real top-down recordings look like, the
thesis' frames included (mid-grey floor with bright walls, thin dark fish, soft offset
shadows, ripples):

* floor brightness, a linear illumination gradient and a floor texture (amplitude, scale);
* fish polarity (dark-on-light or light-on-dark), contrast and a colour tint of fish and floor;
* shadow offset (any direction), strength and softness; glare spots; optical blur, motion
  blur, sensor noise and JPEG-like compression;
* prey length and aspect, the predator's size, body bending (an undulation per fish);
* vignetting.

``video.render.appearance``: ``identical`` (every prey alike, the default) or
``individual``: each prey differs subtly and permanently in size, shade and a marking (a
darker or lighter spot at its own place along the body), as real fish do - the cue an
identity model can learn (idtracker.ai).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ppgail.seeding import numpy_rng


class RenderError(ValueError):
    """Bad input to the renderer (tracks table, sizes); the message names the field."""


APPEARANCES = ("identical", "individual")


@dataclass
class Style:
    """Look of the rendered tank. Sizes are fractions of the frame width (resolution-free)."""

    width: int = 1080
    height: int = 1080
    fps: float = 30.0
    margin: float = 0.04            # tank wall band between the arena and the frame edge
    prey_length: float = 0.015      # thesis: ~30 px in 2048^2 frames -> 16 px at 1080^2
    prey_aspect: float = 0.24       # body width / length
    predator_length: float = 0.075
    predator_aspect: float = 0.14
    head_fraction: float = 0.3      # front part of the predator labelled predator_head
    background: float = 228.0       # grey level of the tank floor
    vignette: float = 0.12          # relative darkening at the frame corners
    noise_std: float = 2.5          # grey levels
    prey_darkness: float = 0.62     # fraction of the light a prey body absorbs (polarity light:
    predator_darkness: float = 0.58  # the fraction of the way to white it brightens)
    head_darkness: float = 0.75
    shadow: bool = True
    shadow_strength: float = 0.22
    shadow_offset: tuple[float, float] = (0.35, 0.45)   # in prey lengths (x, y)
    shadow_blur: float = 0.25                            # Gaussian sigma in prey lengths
    motion_blur: bool = True
    blur_samples: int = 3
    exposure: float = 0.6           # fraction of a frame's displacement smeared
    glare: bool = True
    glare_spots: int = 4
    glare_strength: float = 18.0    # grey levels added at a spot's centre
    walls: bool = True
    wall_clearance: float = 0.5     # fish centres stay this many prey lengths inside the walls
    seed: int = 0
    # -- randomised looks (defaults: the project's own look)
    style: int | None = None        # style seed: draw the look from it (sample_style)
    appearance: str = "identical"   # identical | individual (size, shade, marking per prey)
    polarity: str = "dark"          # dark fish on a light floor, or light fish on a dark one
    gradient: float = 0.0           # relative illumination change across the frame
    gradient_angle: float = 0.0     # its direction, rad
    texture: float = 2.0            # floor unevenness, grey levels (sd)
    texture_scale: float = 2.0      # its correlation length, prey lengths
    tint_floor: tuple[float, float, float] = (1.0, 1.0, 1.0)   # BGR gains of the floor
    tint_fish: tuple[float, float, float] = (1.0, 1.0, 1.0)    # BGR gains of the fish
    blur: float = 0.0               # optical (defocus) blur, Gaussian sigma in px
    jpeg_quality: int = 0           # 0 = off; else each frame goes through JPEG at this quality
    bend: float = 0.0               # body bending amplitude (lateral tail offset, body lengths)
    individual_size: float = 0.07   # appearance=individual: sd of the size factor
    individual_shade: float = 0.12  # ... sd of the contrast factor
    markings: float = 0.35          # ... largest extra contrast of a prey's marking
    wall_gain: float = 0.78         # tank walls' brightness relative to the floor (> 1: lit walls)

    @classmethod
    def from_cfg(cls, node: Any, **over) -> Style:
        d = dict(node or {})
        d.update(over)
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(d) - known)
        if unknown:
            raise RenderError(f"video.render: unknown option(s) {unknown}; known: {sorted(known)}")
        if d.get("style") is not None:
            try:
                seed = int(d["style"])
            except (TypeError, ValueError) as e:
                raise RenderError(f"video.render.style must be null or an integer style seed, got {d['style']!r}") from e
            d.update(sample_style(seed))
        for k in ("shadow_offset", "tint_floor", "tint_fish"):
            if k in d:
                d[k] = tuple(float(v) for v in d[k])
        s = cls(**d)
        if s.width < 32 or s.height < 32:
            raise RenderError(f"video.render: width/height must be >= 32 px, got {s.width}x{s.height}")
        if not (0 < s.prey_length < 0.5 and 0 < s.predator_length < 0.5):
            raise RenderError("video.render: prey_length/predator_length are fractions of the "
                              f"frame width in (0, 0.5), got {s.prey_length}, {s.predator_length}")
        if s.fps <= 0:
            raise RenderError(f"video.render.fps must be > 0, got {s.fps}")
        if s.appearance not in APPEARANCES:
            raise RenderError(f"video.render.appearance must be one of {APPEARANCES}, got {s.appearance!r}")
        if s.polarity not in ("dark", "light"):
            raise RenderError(f"video.render.polarity must be dark or light, got {s.polarity!r}")
        if not 0 <= s.jpeg_quality <= 100:
            raise RenderError(f"video.render.jpeg_quality must be 0 (off) .. 100, got {s.jpeg_quality}")
        return s

    @property
    def prey_length_px(self) -> float:
        return self.prey_length * self.width

    @property
    def predator_length_px(self) -> float:
        return self.predator_length * self.width

    @property
    def arena_px(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the arena (inside the tank walls) in pixels."""
        m = self.margin * min(self.width, self.height)
        return (m, m, self.width - m, self.height - m)

    @property
    def swim_px(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) that the simulated arena maps onto: the tank interior inset by
        ``wall_clearance`` prey lengths, so a fish at the simulation's boundary touches the
        wall instead of lying half over it (a body cannot enter the wall)."""
        c = self.wall_clearance * self.prey_length_px
        x0, y0, x1, y1 = self.arena_px
        return (x0 + c, y0 + c, x1 - c, y1 - c)


def sample_style(style_seed: int) -> dict[str, Any]:
    """Look parameters drawn from ``style_seed`` (stream ``render.style``): ranges chosen to
    span real top-down footage, the thesis' frames (floor ~180 grey, fish ~30 px of 2048,
    aspect ~0.2, soft shadows ~0.5 body lengths away) inside them."""
    r = numpy_rng(style_seed, "render.style")
    u = r.uniform
    light = bool(r.random() < 0.35)
    floor = u(45, 120) if light else u(150, 240)
    prey_len = u(0.011, 0.020)
    ang = u(0, 2 * np.pi)
    off = u(0.15, 0.8)
    colour = r.random() < 0.4
    tint_floor = tuple(float(v) for v in (u(0.85, 1.1, 3) if colour else np.ones(3)))
    tint_fish = tuple(float(v) for v in (u(0.7, 1.25, 3) if colour else np.ones(3)))
    contrast = u(0.35, 0.8)
    return {
        "style": int(style_seed),
        "polarity": "light" if light else "dark",
        "background": float(floor),
        "gradient": float(u(0.0, 0.25)),
        "gradient_angle": float(ang if r.random() < 0.5 else u(0, 2 * np.pi)),
        "texture": float(u(0.0, 7.0)),
        "texture_scale": float(u(0.5, 5.0)),
        "vignette": float(u(0.0, 0.35)),
        "wall_gain": float(u(0.6, 0.9) if r.random() < 0.5 else u(1.1, 1.4)),
        "noise_std": float(u(0.8, 6.0)),
        "prey_length": float(prey_len),
        "prey_aspect": float(u(0.16, 0.3)),
        "predator_length": float(prey_len * u(3.5, 6.0)),
        "predator_aspect": float(u(0.11, 0.17)),
        "prey_darkness": float(contrast),
        "predator_darkness": float(np.clip(contrast * u(0.85, 1.1), 0.25, 0.9)),
        "head_darkness": float(np.clip(contrast * u(1.1, 1.35), 0.3, 0.95)),
        "shadow": bool(r.random() < 0.85),
        "shadow_strength": float(u(0.05, 0.4)),
        "shadow_offset": (float(off * np.cos(ang)), float(off * np.sin(ang))),
        "shadow_blur": float(u(0.15, 0.5)),
        "motion_blur": True,
        "exposure": float(u(0.2, 0.9)),
        "glare": bool(r.random() < 0.7),
        "glare_spots": int(r.integers(1, 7)),
        "glare_strength": float(u(5.0, 30.0)),
        "blur": float(u(0.0, 1.2)),
        "jpeg_quality": int(r.integers(35, 95)) if r.random() < 0.6 else 0,
        "bend": float(u(0.0, 0.25)),
        "tint_floor": tint_floor,
        "tint_fish": tint_fish,
    }


@dataclass
class Individuals:
    """Per-prey appearance (``appearance=individual``): size and contrast factors and a
    marking (position along the body in body lengths, extra contrast, size); constant over
    the video. ``identical`` gives factors 1 and no marking. Bending phases are per fish."""

    size: np.ndarray        # [A]
    shade: np.ndarray       # [A]
    mark_pos: np.ndarray    # [A] in (-0.35, 0.35) body lengths from the centroid
    mark_gain: np.ndarray   # [A] signed extra contrast (0 = none)
    mark_size: np.ndarray   # [A] marking radius in body widths
    phase: np.ndarray       # [A] bending phase
    freq: np.ndarray        # [A] bending frequency, rad / frame

    @classmethod
    def draw(cls, style: Style, n: int) -> Individuals:
        r = numpy_rng(style.seed, "render.individuals")
        phase, freq = r.uniform(0, 2 * np.pi, n), r.uniform(0.15, 0.45, n)
        if style.appearance == "identical":
            one = np.ones(n)
            return cls(one, one.copy(), np.zeros(n), np.zeros(n), np.ones(n), phase, freq)
        size = np.clip(r.normal(1.0, style.individual_size, n), 0.8, 1.25)
        shade = np.clip(r.normal(1.0, style.individual_shade, n), 0.7, 1.35)
        gain = r.uniform(-1.0, 1.0, n) * style.markings
        return cls(size, shade, r.uniform(-0.35, 0.35, n), gain, r.uniform(0.5, 0.9, n), phase, freq)


def bent(template: np.ndarray, length: float, amp: np.ndarray) -> np.ndarray:
    """Per-fish templates [A, K, 2] bent into a C: lateral offset ``amp * L * (u^2 - 1/12)`` at
    ``u`` body lengths from the centroid (the mean offset over the body is ~0, so the
    centroid, the ground truth, stays put); ``amp`` [A] is signed."""
    u = template[:, 0] / length
    out = np.repeat(template[None], len(amp), 0)
    out[:, :, 1] += amp[:, None] * length * (u[None] ** 2 - 1.0 / 12.0)
    return out


__all__ = ["Style", "RenderError", "sample_style", "Individuals", "bent", "APPEARANCES"]
