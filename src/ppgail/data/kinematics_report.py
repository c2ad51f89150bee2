"""The kinematics report of the tensors stage: per-track speed / turn quantiles, suggested
``env.max_turn`` / ``env.max_speed`` for a new video, and the distribution figure
(``ppgail.data.kinematics`` derives the kinematics themselves)."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ppgail.data.kinematics import QUANTILES, Kinematics
from ppgail.data.schema import atomic_path

# --------------------------------------------------------------------------- report


def upper_whisker(x: np.ndarray) -> float:
    """The box plot's upper whisker: the largest value <= Q3 + 1.5 IQR (appendix B fig. 37)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan")
    q1, q3 = np.quantile(x, [0.25, 0.75])
    return float(x[x <= q3 + 1.5 * (q3 - q1)].max())


def quantile_table(kin: Kinematics) -> pd.DataFrame:
    """Quantiles of |Δθ| (appendix B table 2) and of the per-track max speed, per role and
    over all roles: columns ``quantity, role, quantile, value, unit`` plus ``degrees`` for
    the turns."""
    rows = []
    groups = {**{r: v for r, v in kin.turns.items()}, "all": np.concatenate(list(kin.turns.values()))}
    for role, v in groups.items():
        a = np.abs(v[np.isfinite(v)])
        for q in QUANTILES:
            val = float(np.quantile(a, q)) if a.size else float("nan")
            rows.append({"quantity": "abs_turn", "role": role, "quantile": q, "value": val,
                         "unit": "rad", "degrees": math.degrees(val), "n": int(a.size)})
    pt = kin.per_track
    for role in [*kin.turns, "all"]:
        s = pt["max_speed"].to_numpy(float) if role == "all" else \
            pt.loc[pt["role"] == role, "max_speed"].to_numpy(float)
        for q in (0.5, *QUANTILES):
            val = float(np.quantile(s, q)) if s.size else float("nan")
            rows.append({"quantity": "track_max_speed", "role": role, "quantile": q,
                         "value": val, "unit": "distance/time", "degrees": float("nan"),
                         "n": int(s.size)})
        rows.append({"quantity": "track_max_speed_upper_whisker", "role": role,
                     "quantile": float("nan"), "value": upper_whisker(s),
                     "unit": "distance/time", "degrees": float("nan"), "n": int(s.size)})
    return pd.DataFrame(rows)


def suggestions(table: pd.DataFrame) -> dict[str, float]:
    """The thesis' choices for a new video: max turn = the 99 % quantile of |Δθ| (appendix B:
    0.314 rad = 18°), max speed = the upper whisker of the per-track max speeds (fig. 37)."""
    t = table[table["role"] == "all"]
    q99 = t[(t["quantity"] == "abs_turn") & np.isclose(t["quantile"], 0.99)]["value"]
    wh = t[t["quantity"] == "track_max_speed_upper_whisker"]["value"]
    return {"max_turn": float(q99.iloc[0]) if len(q99) else float("nan"),
            "max_speed": float(wh.iloc[0]) if len(wh) else float("nan")}


def kinematics_figure(kin: Kinematics, units: str = "units"):
    """Appendix B figs. 35-37: histogram of Δθ per role (log counts), histogram and box plot
    of the per-track max speed per role; the configured max turn / max speed as lines."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import seaborn as sns

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    turns = pd.DataFrame({
        "turn_deg": np.degrees(np.concatenate(list(kin.turns.values()))),
        "role": np.concatenate([[r] * len(v) for r, v in kin.turns.items()]),
    })
    if len(turns):
        sns.histplot(turns, x="turn_deg", hue="role", bins=90, ax=ax[0], element="step",
                     stat="percent", common_norm=False)
        ax[0].set_yscale("log")
    for s in (-1, 1):
        ax[0].axvline(s * math.degrees(kin.max_turn), color="k", ls="--", lw=1)
    ax[0].set_xlabel("heading change Δθ per frame [deg]")
    ax[0].set_ylabel("frames of the role [%] (log)")
    ax[0].set_title(f"Δθ (dashed: ±env.max_turn = {math.degrees(kin.max_turn):.1f}°)")
    pt = kin.per_track
    top = 1.15 * max(kin.max_speed, float(pt["max_speed"].max()) if len(pt) else 0.0)
    if len(pt):
        sns.histplot(pt, x="max_speed", hue="role", bins=np.linspace(0, top, 41), ax=ax[1],
                     element="step", stat="percent", common_norm=False)
        sns.boxplot(pt, x="role", y="max_speed", ax=ax[2])
    ax[1].axvline(kin.max_speed, color="k", ls="--", lw=1)
    ax[2].axhline(kin.max_speed, color="k", ls="--", lw=1)
    ax[1].set_xlim(0, top)
    ax[2].set_ylim(0, top)
    ax[1].ticklabel_format(axis="x", useOffset=False, style="plain")
    ax[2].ticklabel_format(axis="y", useOffset=False, style="plain")
    ax[1].set_xlabel(f"max speed per track [{units}]")
    ax[1].set_ylabel("tracks of the role [%]")
    ax[1].set_title(f"max speed per track (dashed: env.max_speed = {kin.max_speed:g})")
    ax[2].set_xlabel("role")
    ax[2].set_ylabel(f"max speed per track [{units}]")
    ax[2].set_title("box plot of max speed per track")
    fig.tight_layout()
    return fig


def write_kinematics_report(
    kin: Kinematics, out_dir: str | os.PathLike, units: str = "units"
) -> dict[str, Any]:
    """Write ``kinematics_quantiles.csv``, ``max_speed_per_track.csv`` and ``kinematics.png``
    under ``out_dir`` (atomically); return the paths, the suggestions and the figure."""
    out = Path(out_dir)
    table = quantile_table(kin)
    paths = {"quantiles": out / "kinematics_quantiles.csv",
             "per_track": out / "max_speed_per_track.csv",
             "figure": out / "kinematics.png"}
    with atomic_path(paths["quantiles"]) as tmp:
        table.to_csv(tmp, index=False)
    with atomic_path(paths["per_track"]) as tmp:
        kin.per_track.to_csv(tmp, index=False)
    fig = kinematics_figure(kin, units)
    with atomic_path(paths["figure"]) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return {"paths": paths, "quantiles": table, "suggest": suggestions(table), "figure": fig}
