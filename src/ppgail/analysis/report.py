"""What every evaluation section shares: the context it runs in, the outputs it writes
(files, tracker metrics, ``summary.md`` sections) and small helpers."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ppgail.analysis.style import save_figure
from ppgail.data.schema import atomic_path
from ppgail.seeding import generator


@dataclass
class Context:
    """One evaluation: config (the checkpoint's nodes merged in), expert dataset, arena,
    the trained policy sets ``named`` (``{"gail": ..., "bc": ...}``; ``gail`` = the located
    checkpoint), every source of the long-horizon comparison ``sources`` (``gail_best``,
    ``gail_last``, ``bc``, ``random``), the arena unit and the device."""

    cfg: object
    ds: object
    arena: object
    named: dict
    units: str
    device: torch.device
    sources: dict = field(default_factory=dict)
    snapshots: dict = field(default_factory=dict)  # {generation: policies} of the run's last 20 %
    final_generation: int | None = None             # last.pt's generation (with snapshots)

    def generator(self, name: str, device=None) -> torch.Generator:
        """The section's named random stream (``ppgail.seeding``)."""
        return generator(int(self.cfg.seed), f"evaluate/{name}",
                         self.device if device is None else device)

    def windows(self, n: int, name: str) -> torch.Tensor:
        """``n`` distinct validation windows (all windows when there is no val split)."""
        idx = self.ds.split.get("val")
        if idx is None or idx.numel() == 0:
            idx = torch.arange(self.ds.n_windows)
        g = self.generator(f"{name}/windows", "cpu")
        return idx.cpu()[torch.randperm(idx.numel(), generator=g)[:n]]


class Outputs:
    """Collects written files, metrics, summary lines; logs to the tracker as it goes."""

    def __init__(self, out_dir: Path, tracker):
        self.dir, self.tracker = Path(out_dir), tracker
        self.files: list[Path] = []
        self.metrics: dict[str, float] = {}
        self.sections: list[str] = []
        self.skipped: dict[str, str] = {}

    def add(self, *paths: Path) -> None:
        for p in paths:
            self.files.append(Path(p))
            self.tracker.log_artifact(p, artifact_path="evaluate")

    def fig(self, fig, name: str) -> Path:
        p = save_figure(fig, self.dir / name)
        self.add(p)
        return p

    def csv(self, table: pd.DataFrame, name: str) -> Path:
        p = self.dir / name
        with atomic_path(p) as tmp:
            table.to_csv(tmp, index=False, float_format="%.6g")
        self.add(p)
        return p

    def log(self, metrics: dict[str, float]) -> None:
        m = {k: float(v) for k, v in metrics.items() if np.isfinite(v)}
        self.metrics.update(m)
        self.tracker.log_metrics(m, step=0)

    def section(self, title: str, body: str) -> None:
        self.sections.append(f"## {title}\n\n{body.strip()}\n")


def markdown_table(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    """A DataFrame as a Markdown table (floats formatted with ``floatfmt``; NaN blank)."""
    def cell(v):
        if isinstance(v, (float, np.floating)):
            return "" if not np.isfinite(v) else format(float(v), floatfmt)
        return str(v)

    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def units_of(cfg) -> str:
    return "px" if str(cfg.expert.get("source", "")) == "video" else "arena units"


def write_summary(out: Outputs, cfg, ckpt: Path, run_id, meta: dict, seconds: float) -> Path:
    """``summary.md``: the run's header, what was skipped and why, every section."""
    head = [
        f"# Evaluation: {cfg.expert.name}",
        "",
        f"- checkpoint: `{ckpt}` ({meta.get('kind', 'gail')}, generation "
        f"{meta.get('generation', '?')})",
        f"- MLflow run: `{run_id}`" if run_id else "- MLflow run: none (tracker=none)",
        f"- arena {cfg.env.width:g} x {cfg.env.height:g}, max turn "
        f"{math.degrees(float(cfg.env.max_turn)):.1f} deg/step; {seconds:.0f} s",
        "",
    ]
    if out.skipped:
        head += ["Skipped:", ""] + [f"- {k}: {v}" for k, v in out.skipped.items()] + [""]
    path = out.dir / "summary.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(head) + "\n" + "\n".join(out.sections))
    return path
