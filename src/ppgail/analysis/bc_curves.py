"""BC learning curves, one panel per role (the bc stage writes ``<bc stem>_curves.png``).

Training and validation loss per epoch, the constant-action baseline dashed and the best epoch
(whose weights BC keeps) dotted. With ``bc.attack_share`` the validation MSE of the attack
frames and of the others are drawn beside the plain one: the prey learn the flee in a sudden
drop of the attack frames' error, and that drop first costs the other frames (schooling) part
of their fit, which they win back only with more epochs (docs/results.md, session 17). A panel
whose run stopped at ``bc.max_epochs`` before early stopping is titled "still improving".
With one predator a second axis draws the share of validation frames near the target on which
the role turns the expert's way, per epoch, beside the expert's own share (chance: 0.5).
"""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from ppgail.analysis.style import ROLE_COLORS, use_style

# history column -> (legend label, line style); every one is an MSE of the deterministic action
# (with bc.loss=nll the training loss is an NLL, on another scale, and is not drawn)
CURVES = (
    ("train_mse", "train", (0, (4, 2))),
    ("val_mse", "validation", "-"),
    ("val_attack_mse", "validation, attack frames", "-"),
    ("val_rest_mse", "validation, other frames", "-"),
)
SHADES = {"val_attack_mse": "#d62728", "val_rest_mse": "#2ca02c"}


def history_table(results: Mapping) -> pd.DataFrame:
    """Every role's per-epoch history (``BCResult.history``) in one long table with a ``role``
    column, epochs counted from 1."""
    rows = [{"role": role, **row, "epoch": int(row["epoch"]) + 1}
            for role, res in results.items() for row in res.history]
    return pd.DataFrame(rows)


def figure(results: Mapping):
    """The figure of ``{role: BCResult}`` (module docstring)."""
    import matplotlib.pyplot as plt

    use_style()
    roles = list(results)
    fig, axes = plt.subplots(1, len(roles), figsize=(6.0 * len(roles), 4.0), squeeze=False)
    for ax, role in zip(axes[0], roles, strict=True):
        res = results[role]
        df = history_table({role: res})
        colour = ROLE_COLORS.get(role, "#9467bd")
        for col, name, ls in CURVES:
            if col in df and df[col].notna().any():
                ax.plot(df["epoch"], df[col], ls=ls, lw=1.6, color=SHADES.get(col, colour), label=name)
        ax.axhline(res.baseline_mse, color="0.4", ls=(0, (2, 2)), lw=1.2, label="constant action")
        ax.axvline(res.best_epoch + 1, color="0.2", ls=":", lw=1.2, label=f"best epoch ({res.best_epoch + 1})")
        state = "early stopping" if res.converged else "still improving at bc.max_epochs"
        ax.set_title(f"BC {role}\n{res.epochs} epochs, {state}", fontsize=11)
        ax.set_xlabel("epoch")
        ax.set_ylabel("MSE of the deterministic action")
        handles, labels = ax.get_legend_handles_labels()
        top = ax  # the legend goes on the topmost axis, over every line
        if "val_turn_share" in df and df["val_turn_share"].notna().any():  # one predator: the turn
            tw = top = ax.twinx()
            tw.grid(False)
            tw.plot(df["epoch"], df["val_turn_share"], color="#7f7f7f", lw=1.4, marker=".",
                    label="turns the expert's way (validation, near the target)")
            tw.axhline(float(df["expert_turn_share"].iloc[0]), color="#7f7f7f", ls=(0, (1, 1)), lw=1.0,
                       label="the expert's share")
            tw.axhline(0.5, color="#bbbbbb", ls="-", lw=0.8)
            tw.set_ylim(0.0, 1.0)
            tw.set_ylabel("share of frames turning the expert's way")
            h2, l2 = tw.get_legend_handles_labels()
            handles, labels = handles + h2, labels + l2
        top.legend(handles, labels, fontsize=8, loc="best", framealpha=0.85)
    fig.tight_layout()
    return fig
