"""Stage ``evaluate``: evaluation and explanation of trained policies (thesis ch. 6).

    python -m ppgail.stages.evaluate run_id=<MLflow run id of a GAIL run>
    python -m ppgail.stages.evaluate checkpoint=data/gail/<expert>/<run>/best.pt
    python -m ppgail.stages.evaluate expert=video        # latest finished GAIL run of that expert

Which policies (top-level keys, conf/evaluate/default.yaml):

* ``checkpoint=``: a GAIL checkpoint file, or a GAIL run directory (``evaluate.which``:
  ``best.pt`` -- the rollout policies of the generation with the best Sinkhorn band ratio --
  or ``last.pt`` -- the rollout policies at the end: the EMA's weights once the EMA holds
  weights, as the run's own final verdicts; :func:`ppgail.models.checkpoint.rollout_weights`);
* ``run_id=``: the GAIL run's directory comes from its ``run_dir`` tag; if it is not on this
  machine, the ``checkpoints/best.pt`` artifact of the run is downloaded;
* neither: the most recent GAIL run directory of the expert under ``paths.gail`` that holds
  a ``summary.json`` (a finished run).

The policies are rebuilt with the configuration stored in the checkpoint (its ``env``,
``expert``, ``policy``, ``windows`` nodes replace the command line's), evaluated on the expert
dataset of that expert (``paths.tensors``), and every result is written under
``paths.evaluate`` and logged as artifacts (folder ``evaluate/``) and metrics of the GAIL run
(reopened; a checkpoint without a known run gets a new ``evaluate`` run):

* ``long_horizon*.csv``, ``long_<metric>.png``, ``long_pursuit.png``, ``tracks/<source>.parquet``:
  the long-horizon comparison (``evaluate.horizon`` steps from held-out initial states;
  expert, GAIL best and last, BC, random), metrics ``final/long/...``
  (``ppgail.analysis.long_horizon``); ``long_horizon_paired.csv`` and ``long_paired.png``:
  each source against ``bc_start`` (else BC), a paired bootstrap over the starts
  (``ppgail.analysis.paired``);
* ``compare.png/.csv`` (§6.1 fig. 23-24), metrics ``eval_final/<source>/<metric>_mean|_std|_in_band``;
* ``maps_<role>.png`` (§6.2 fig. 25-27);
* ``prediction_<policy>_<role>.csv/.md``, ``prediction_<role>.png``, ``prediction_fan.png``
  (§6.3, appendix E), metrics ``eval_final/prediction/<policy>/<role>/...``;
* ``leadership.png``, ``leadership_<policy>.mp4`` (§6.4 fig. 31-32);
* ``clusters_scree.png``, ``clusters_<policy-or-expert>.png``, ``clusters.csv`` (§5.4, app. D);
* ``movie.mp4`` (+ ``movie_still.png``): expert vs policy, side by side;
* ``summary.md`` linking all of them.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

from ppgail.analysis import (
    clusters,
    compare,
    flee,
    goal,
    leadership,
    long_horizon,
    movies,
    policy_maps,
    prediction,
)
from ppgail.analysis.report import Context, Outputs, units_of, write_summary
from ppgail.analysis.runs import EvaluateError, eval_config, latest_gail_run, locate, sibling
from ppgail.config import CONF_DIR, setup_job
from ppgail.models.checkpoint import (
    CheckpointError,
    load_policies,
    random_policies,
    read_checkpoint,
)
from ppgail.seeding import generator
from ppgail.sim.arena import Arena
from ppgail.train.bc_noise import start_scale

__all__ = ["EvaluateError", "EvaluateResult", "latest_gail_run", "locate", "run"]
SECTIONS = (long_horizon, flee, compare, policy_maps, prediction, leadership, clusters, movies)


def selected_sections(cfg) -> tuple:
    """``evaluate.sections`` (names of ``ppgail.analysis`` modules; null = all, in order)."""
    want = cfg.evaluate.get("sections")
    if want is None:
        return SECTIONS
    names = {m.__name__.rsplit(".", 1)[1]: m for m in SECTIONS}
    bad = [w for w in want if w not in names]
    if bad:
        raise EvaluateError(f"evaluate.sections: unknown section(s) {bad}; expected a subset of {list(names)}")
    return tuple(names[w] for w in want)


@dataclass
class EvaluateResult:
    out_dir: Path
    summary: Path
    checkpoint: Path
    run_id: str | None
    files: list[Path] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)


def noise_sources(specs) -> dict[str, dict]:
    """``evaluate.start_scales`` (a list of per-role mappings, e.g. ``[{predator: 0.5, prey:
    1.0}]``; null = none) as ``{source name: mapping}``, named ``bc_noise_<role><scale>...``
    (``bc_noise_predator0.5_prey1``): BC with that noise set (``train.start_scale``'s
    :func:`ppgail.train.bc_noise.start_scale`), no GAIL. Errors name the field."""
    from omegaconf import OmegaConf

    if specs is None:
        return {}
    specs = OmegaConf.to_container(specs, resolve=True) if OmegaConf.is_config(specs) else specs
    if not isinstance(specs, list):
        raise ValueError(f"evaluate.start_scales must be a list of per-role noises, e.g. "
                         f"[{{predator: 0.5, prey: 1.0}}], got {specs!r}")
    out = {}
    for spec in specs:
        if not isinstance(spec, dict) or not spec or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in spec.values()):
            raise ValueError(f"evaluate.start_scales: each entry must map roles to positive "
                             f"pre-squash scales, e.g. {{prey: 1.0}}, got {spec!r}")
        out["bc_noise_" + "_".join(f"{r}{float(v):g}" for r, v in sorted(spec.items()))] = spec
    return out


def policy_sets(cfg, ds, ckpt: Path, device) -> tuple[dict, dict, dict, dict]:
    """``(named, sources, meta, skipped)``: the located checkpoint (``named["gail"]``), BC when
    ``paths.bc`` exists, and the long-horizon sources gail_best / gail_last / bc / random (a
    checkpoint file named otherwise, such as the snapshot ``snapshots/g000064.pt``, is the source
    ``gail_g000064`` beside its run's best.pt and last.pt when they exist; and
    ``gail_online``, ``last.pt``'s online weights, with ``evaluate.online``; and
    ``bc_start``, BC with ``train.start_scale``'s noise, when that is set, and one source per
    entry of ``evaluate.start_scales``, :func:`noise_sources`)."""
    where = f"the expert dataset {cfg.paths.tensors}"
    gail, meta = load_policies(ckpt, ds, cfg.policy, device, where)
    named, skipped = {"gail": gail}, {}
    sources = {}
    run = {n: ckpt if ckpt.name == f"{n}.pt" else sibling(ckpt, f"{n}.pt") for n in ("best", "last")}
    for name, p in run.items():
        if p is None:
            skipped[f"gail_{name}"] = f"no {name}.pt beside {ckpt}"
        else:
            sources[f"gail_{name}"] = gail if p == ckpt else load_policies(
                p, ds, cfg.policy, device, where)[0]
    if ckpt not in run.values():  # a snapshot or a renamed file: a source of its own
        sources[f"gail_{ckpt.stem}"] = gail
    if cfg.evaluate.get("online", False):  # last.pt's online weights beside the EMA's (gail_last)
        p = run["last"]
        if p is None:
            skipped["gail_online"] = f"no last.pt beside {ckpt}"
        else:
            sources["gail_online"] = load_policies(p, ds, cfg.policy, device, where, online=True)[0]
    bc_path = Path(cfg.paths.bc)
    if bc_path.exists():
        try:
            named["bc"] = sources["bc"] = load_policies(bc_path, ds, cfg.policy, device, where)[0]
        except CheckpointError as err:  # a stale BC file must not stop the evaluation
            skipped["bc"] = str(err)
        spec = cfg.train.get("start_scale")  # bc_start: GAIL's starting point, BC with its noise
        noised = ({"bc_start": spec} if spec is not None else {}) | noise_sources(
            cfg.evaluate.get("start_scales"))  # and BC at other noises, one source each
        for name, noise in noised.items() if "bc" in sources else ():
            sources[name] = {r: copy.deepcopy(p) for r, p in sources["bc"].items()}
            start_scale(sources[name], ds, noise, int(cfg.seed))
    else:
        skipped["bc"] = f"no BC checkpoint at {bc_path}"
    sources["random"] = random_policies(gail, generator(int(cfg.seed), "evaluate/random"), device)
    if cfg.evaluate.get("role_swap", False):
        from ppgail.analysis.long_horizon import role_swaps

        swaps = role_swaps(sources)
        if not swaps:
            skipped["role_swap"] = "evaluate.role_swap needs a predator, last.pt and a BC checkpoint"
        sources.update(swaps)
    return named, sources, meta, skipped


def run(cfg: DictConfig) -> EvaluateResult:
    """Evaluate the located checkpoint (module docstring); returns what was written."""
    from ppgail.data.tensors import load_dataset
    from ppgail.tracking import make_tracker

    device = setup_job(cfg)
    t0 = time.perf_counter()
    ckpt, run_id = locate(cfg)
    ecfg = eval_config(cfg, read_checkpoint(ckpt)[1])
    ds = load_dataset(ecfg.paths.tensors, device)
    named, sources, meta, skipped = policy_sets(ecfg, ds, ckpt, device)
    arena = Arena.from_cfg(ecfg.env, int(ds.n_prey), int(ds.n_predators), device)
    out_dir = Path(ecfg.paths.evaluate)
    out_dir.mkdir(parents=True, exist_ok=True)
    tracker = make_tracker(cfg)
    tags = {"evaluate/checkpoint": str(ckpt)}
    with tracker.start_run(ecfg, stage="evaluate", run_id=run_id, tags=tags):
        run_id = tracker.run_id
        tracker.set_tags(tags)
        out = Outputs(out_dir, tracker)
        out.skipped.update(skipped)
        sections = selected_sections(ecfg)
        snaps, final = ({}, None) if long_horizon not in sections else goal.snapshot_sources(
            ckpt, ds, ecfg.policy, device, goal.settings(ecfg)[2],
            f"the expert dataset {ecfg.paths.tensors}")  # read only by the long-horizon section
        ctx = Context(ecfg, ds, arena, named, units_of(ecfg), device, sources, snaps, final)
        with torch.no_grad():
            for section in sections:
                section.report(ctx, out)
        summary = write_summary(out, ecfg, ckpt, run_id, meta, time.perf_counter() - t0)
        tracker.log_artifact(summary, artifact_path="evaluate")
    print(f"[evaluate] {len(out.files)} files under {out_dir}; summary {summary}")
    return EvaluateResult(out_dir, summary, ckpt, run_id, out.files, out.metrics, out.skipped)


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
