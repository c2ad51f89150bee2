"""Figure style and figure IO shared by every analysis (thesis ch. 6 pictures).

One look for all figures: seaborn ``whitegrid`` with readable fonts on the Agg backend (no
display needed), one colour per source and per role, PNGs written atomically.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import seaborn as sns  # noqa: E402

from ppgail.data.schema import atomic_path  # noqa: E402

# one colour per data source (expert red as in thesis fig. 28-30), per role
SOURCE_COLORS = {
    "expert": "#c0392b",
    "gail": "#1f77b4",
    "bc": "#2ca02c",
    "couzin": "#7f7f7f",
    "random": "#ff7f0e",
}
ROLE_COLORS = {"predator": "#d62728", "prey": "#1f77b4"}
TURN_CMAP = "RdBu_r"  # diverging, centred at 0 (turns)
WEIGHT_CMAP = "viridis"  # sequential (attention weights in [0, 1])


def use_style() -> None:
    """Seaborn whitegrid, talk-sized fonts scaled down a little, tight layouts."""
    sns.set_theme(style="whitegrid", context="notebook", font_scale=1.1)
    plt.rcParams.update({"figure.dpi": 110, "savefig.dpi": 130, "axes.titleweight": "bold",
                         "figure.autolayout": False})


def source_color(name: str) -> str:
    return SOURCE_COLORS.get(name, "#9467bd")


def save_figure(fig, path: str | Path) -> Path:
    """Write ``fig`` as PNG at ``path`` atomically and close it."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)
    return path


def figure_to_rgb(fig):
    """The rendered figure as an ``[H, W, 3]`` uint8 array (for movies)."""
    import numpy as np

    fig.canvas.draw()
    buf = np.asarray(fig.canvas.buffer_rgba())
    return buf[..., :3].copy()
