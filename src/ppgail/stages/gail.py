"""The GAIL job behind ``python train.py``: resolve the inputs (expert dataset, frozen
encoders, BC policies) by calling the stages, train Algorithm 1
(``ppgail.train.gail.GailTrainer``), log every generation to the tracker, checkpoint, and
end with held-out verdicts (``ppgail.train.evaluation``).

End of a run: ``best.pt`` (selected on the in-run training-split evaluations) and the final
policies are each rolled out ``train.final_batches`` times from validation initial states
and compared with validation expert windows; the verdict is the held-out mean against the
validation expert-vs-expert band, plus the fraction of in-run evaluations in the last 20 %
of generations inside the band ("sustained"). Logged as
``final/<best|last>/<role>/<metric>_mean|_std|_band_upper|_in_band|_sustained``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

from ppgail.config import CONF_DIR, active_stabilisers, per_role, setup_job
from ppgail.train import run_state as rs_mod
from ppgail.train.evaluation import METRICS, Evaluator, verdicts
from ppgail.train.gail import GailTrainer, NonFiniteError  # noqa: F401  (re-exported)
from ppgail.train.long_eval import long_sustained
from ppgail.train.run_state import ResumeError, RunState, Summary, run_dir

log = logging.getLogger(__name__)


def build(cfg: DictConfig, device: torch.device) -> GailTrainer:
    """The trainer with its inputs resolved through the stages (built when missing)."""
    from ppgail.stages import inputs

    ds = inputs.expert_dataset(cfg, device)
    encs = inputs.encoders(cfg, ds, device)
    bc = inputs.bc_policies(cfg, ds, device) if "bc_pretrain" in active_stabilisers(cfg) else None
    return GailTrainer(cfg, ds, encs, device, bc=bc)


def _flush(tracker, rs: RunState) -> None:
    for step, m in rs.pending:
        tracker.log_metrics(m, step=step)
    rs.pending = []


def _checkpoint(trainer, ev, rs: RunState, rdir: Path, cfg, tracker) -> Path:
    """Atomically write ``last.pt`` (with the pending metrics in it), then flush the metrics."""
    path = rdir / "last.pt"
    meta = {"kind": "gail", "generation": trainer.generation}
    rs_mod.save(path, rs_mod.trainer_state(trainer, ev, rs), cfg, meta)
    _flush(tracker, rs)
    rs_mod.save(path, rs_mod.trainer_state(trainer, ev, rs), cfg, meta)  # pending now empty
    return path


def _sweep_name(cfg: DictConfig) -> str | None:
    """``cfg.sweep`` or, inside a Hydra multirun, the sweep directory (one tag per sweep)."""
    if cfg.get("sweep"):
        return str(cfg.sweep)
    try:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
        if str(hc.mode) == "RunMode.MULTIRUN":
            return str(hc.sweep.dir)
    except (ValueError, AttributeError):
        pass
    return None


def held_out_verdicts(trainer, ev_train, rs: RunState, rdir: Path) -> tuple[dict, dict]:
    """``final/...`` metrics of ``best.pt`` and the final policies on the validation split
    (falls back to the training split, stated in the metrics, when there is no validation
    split large enough)."""
    cfg = trainer.cfg
    K = int(cfg.train.get("final_batches", 10))
    n_val = int(trainer.ds.split.get("val", torch.zeros(0)).numel())
    split = "val" if n_val >= 4 else "train"
    if split == "train":
        print(f"[gail] the validation split has {n_val} windows (< 4): held-out verdicts are "
              "measured on the TRAINING split instead")
    size = min(trainer.n_eval, int(trainer.ds.split[split].numel()) // 2)
    ev = Evaluator(trainer, split, size)
    band = ev.compute_baseline()
    out = {"final/split_is_val": float(split == "val"), "final/batch_size": float(size)}
    sources = {"last": trainer.rollout_policies()}
    best_path = rdir / "best.pt"
    if best_path.exists():
        sources["best"] = rs_mod.policies_from(trainer, rs_mod.load(best_path)["state"])
    for name, pols in sources.items():
        held = ev.held_out(pols, K, name)
        out.update(verdicts(held, band, rs.history, ev_train.baseline, trainer.M, name))
    if ev_train.long.enabled:
        out.update(long_sustained(rs.history, trainer.roles, trainer.M))
    if ev_train.long.freezing:  # train.long_eval.freeze_ratio: where each role was stopped
        out.update({f"final/frozen/{r}/generation": float(trainer.frozen.get(r, math.nan))
                    for r in ev_train.long.freeze_roles})
    bands = {s: {r: {k: {"mean": b.mean, "std": b.std, "upper": b.upper} for k, b in d.items()}
                 for r, d in bd.items()}
             for s, bd in (("train", ev_train.baseline), (split if split == "val" else "heldout", band))}
    return out, bands


COLLAPSED_STD = 0.05


def warn_collapsed_encoder(spread: dict, critic_mode: str | dict) -> list[str]:
    """Warn (and return the roles) when a role's frozen-encoder embedding std is below
    :data:`COLLAPSED_STD` while its critic reads the embedding (``critic_mode``: one mode,
    or one per role)."""
    mode = {r: per_role(critic_mode, r, "embedding") for r in spread}
    bad = [r for r, v in spread.items() if v < COLLAPSED_STD and mode[r] != "features"]
    for r in bad:
        log.warning("the %s encoder is collapsed: its expert embeddings have std %.3f (VICReg "
                    "target 1), so a critic on them (critic.input=%s) has almost nothing to "
                    "tell expert from policy by; train the encoder longer (train.encoder_epochs, "
                    "encoder.epochs) or use critic.input=features", r, spread[r], mode[r])
    return bad


def _tag(v) -> str:
    """An MLflow tag value: a per-role setting ``{predator: a, prey: b}`` as ``predator:a,prey:b``."""
    return ",".join(f"{k}:{x}" for k, x in v.items()) if isinstance(v, dict) else str(v)


def verdict_text(summary: Summary) -> str:
    lines = [f"  held-out verdicts ({'validation' if summary.final.get('final/split_is_val') else 'TRAINING'} "
             f"split, {int(summary.final.get('final/batch_size', 0))} windows per batch; "
             "mean +/- sd over fresh batches; band = expert-vs-expert upper edge; "
             "sustained = share of in-run evaluations in the last 20 % of generations inside the band):"]
    for src in ("best", "last"):
        for key in sorted(k for k in summary.final if k.startswith(f"final/{src}/") and k.endswith("_mean")):
            base = key[: -len("_mean")]
            _, _, role, metric = base.split("/")
            f = summary.final
            ok = "IN BAND" if f[f"{base}_in_band"] else "outside"
            sus = f[f"{base}_sustained"]
            lines.append(f"  {src:4s} {role:8s} {metric:14s} {f[key]:.4g} +/- {f[f'{base}_std']:.3g}  "
                         f"band <= {f[f'{base}_band_upper']:.4g}: {ok}; sustained "
                         f"{'n/a' if math.isnan(sus) else f'{sus:.0%}'}")
    for key in sorted(k for k in summary.final if k.startswith("final/long_sustained/")):
        v = summary.final[key]
        lines.append(f"  long-horizon (training states, train.long_eval) {key.split('/')[2]} "
                     f"feat_sinkhorn inside its band in the last 20 %: "
                     f"{'n/a' if math.isnan(v) else f'{v:.0%}'}")
    for key in sorted(k for k in summary.final if k.startswith("final/frozen/")):
        v = summary.final[key]
        lines.append(f"  {key.split('/')[2]} " + ("never stopped (train.long_eval.freeze_ratio)" if math.isnan(v)
                     else f"stopped at generation {int(v)} (train.long_eval.freeze_ratio): last.pt "
                          "holds the weights judged there"))
    if summary.best_generation is not None:
        lines.append(f"  best.pt = generation {summary.best_generation}, selected as the minimum of the "
                     "in-run training-split evaluations (its values above are held-out, not the selected minimum)")
    return "\n".join(lines)


def stop_reason(train, now: float, t_start: float, t_job: float) -> str | None:
    """Why the generation loop stops before ``train.num_generations``, or None:
    ``train.time_budget_s`` of training (equal wall-clock comparisons; a resumed run counts its
    earlier training), or ``train.deadline_s`` since this job started, its inputs (simulation,
    tensors, encoder, BC) included, so that a whole command fits a wall-clock limit on a slower
    machine. Either may stop the loop before its first generation (the policies are then the
    start's)."""
    budget, deadline = train.get("time_budget_s"), train.get("deadline_s")
    if budget is not None and now - t_start > float(budget):
        return f"train.time_budget_s={float(budget):g} (equal wall-clock comparisons)"
    if deadline is not None and now - t_job > float(deadline):
        return f"train.deadline_s={float(deadline):g} (since the job started, its inputs included)"
    return None


def run(cfg: DictConfig, callback=None) -> Summary:
    """Train co-evolutionary GAIL per ``cfg``. ``callback(trainer, metrics)`` runs after every
    generation (tests use it to simulate a kill)."""
    from tqdm.auto import tqdm

    from ppgail.data.schema import atomic_path
    from ppgail.tracking import make_tracker

    t_job = time.perf_counter()  # train.deadline_s counts from here: the inputs (BC, ...) included
    device = setup_job(cfg)
    rdir = run_dir(cfg)
    last_path = rdir / "last.pt"
    resume = bool(cfg.get("resume", False))
    if resume and not last_path.exists():
        raise ResumeError(f"resume=true but there is no checkpoint {last_path} for this run "
                          "(run folder of this config); start a fresh run with resume=false")
    trainer = build(cfg, device)
    ev = Evaluator(trainer, "train")
    rs = RunState()
    rdir.mkdir(parents=True, exist_ok=True)
    if not resume:  # a fresh run in an old folder: no snapshot of another run may stay
        for p in rs_mod.snapshot_paths(rdir).values():
            p.unlink()
    if resume:
        rs = rs_mod.load_trainer_state(trainer, ev, rs_mod.load(last_path)["state"], last_path)
        print(f"[gail] resuming {rdir} at generation {trainer.generation} (MLflow run {rs.run_id})")
    tracker = make_tracker(cfg)
    tags = {"run_dir": str(rdir), "stabilisers": ",".join(active_stabilisers(cfg)) or "none",
            "trainer": trainer.trainer_label, "critic_input": _tag(trainer.critic_mode)}
    sweep = _sweep_name(cfg)
    if sweep:
        tags["sweep"] = sweep
    with tracker.start_run(cfg, stage="gail", run_id=rs.run_id, tags=tags):
        rs.run_id = tracker.run_id
        if rs.pending:  # metrics written into the checkpoint but maybe not yet logged
            have = set(tracker.logged_steps("perf/gen_seconds"))
            rs.pending = [(s, m) for s, m in rs.pending if s not in have]
            _flush(tracker, rs)
        if not ev.baseline:
            base = {}
            for r, d in ev.compute_baseline().items():
                for k, b in d.items():
                    base[f"baseline/{r}/{k}_mean"] = b.mean
                    base[f"baseline/{r}/{k}_std"] = b.std
            if ev.long.enabled:  # the reference of the long-horizon curves (training states)
                base.update(ev.long.expert_metrics())
            for r, (before, after) in trainer.start_scale.items():  # train.start_scale
                base[f"start/{r}/noise_scale_before"], base[f"start/{r}/noise_scale"] = before, after
            spread = ev.embedding_spread()
            base.update({f"encoder/{r}/embedding_std": v for r, v in spread.items()})
            tracker.log_metrics(base, step=0)
            warn_collapsed_encoder(spread, trainer.critic_modes)
            print("[gail] expert band (MC, disjoint training-split expert batches of "
                  f"{ev.n_eval} windows): " + ", ".join(f"{k}={v:.4g}" for k, v in base.items()))
        M = trainer.M
        t_start = time.perf_counter() - float(rs.last.get("perf/elapsed_s", 0.0))
        every = int(cfg.train.get("snapshot_every") or 0)  # train.snapshot_every
        bar = tqdm(total=M, initial=trainer.generation, desc=f"gail {cfg.expert.name}", unit="gen")
        try:
            while trainer.generation < M:
                reason = stop_reason(cfg.train, time.perf_counter(), t_start, t_job)
                if reason:
                    print(f"\n[gail] {reason} reached after {trainer.generation} generations: stopping")
                    trainer.M = M = trainer.generation
                    _checkpoint(trainer, ev, rs, rdir, cfg, tracker)
                    break
                gen = trainer.generation
                try:
                    m, snap = trainer.generation_step(ev)
                except FloatingPointError as e:  # NonFiniteError of any trainer
                    good = last_path if last_path.exists() else None
                    tracker.set_tags({"stopped": f"non-finite at generation {gen}"})
                    raise NonFiniteError(
                        f"{e}: stopping the run. The last good checkpoint is kept "
                        f"({good or 'none yet'}); lower es.<role>.lr / critic.<role>.lr or enable "
                        "stabilisers (es_clip, disc_noise), then resume=true"
                    ) from None
                m["perf/elapsed_s"] = time.perf_counter() - t_start
                rs.pending.append((gen, m))
                rs.last.update(m)
                evals = {k: v for k, v in m.items() if k.startswith(("eval/", "long/"))}
                if evals:
                    rs.history.append((gen, evals))
                score = trainer.best_key(m)
                if score < rs.best["score"]:
                    rs.best = {"score": score, "generation": gen, "values": evals}
                    rs_mod.save_best(rdir / "best.pt", trainer, snap, gen, evals, cfg)
                trainer.generation = gen + 1
                if every > 0 and trainer.generation % every == 0:  # before last.pt: a resumed
                    rs_mod.save_snapshot(rdir, trainer, cfg)        # run rewrites it, never skips it
                if trainer.generation % int(cfg.train.checkpoint_every) == 0 or trainer.generation == M:
                    _checkpoint(trainer, ev, rs, rdir, cfg, tracker)
                post = {}
                for r in trainer.roles:
                    if f"eval/{r}/sinkhorn" in rs.last:
                        post[f"{r[:4]}_sk"] = f"{rs.last[f'eval/{r}/sinkhorn']:.3g}"
                    k = r if trainer.mode == "per_role" else "joint"
                    post[f"{k[:4]}_gap"] = f"{rs.last.get(f'critic/{k}/gap', float('nan')):.3g}"
                post["s/gen"] = f"{m['perf/gen_seconds']:.1f}"
                bar.set_postfix(post)
                bar.update(1)
                if callback is not None:
                    callback(trainer, m)
        finally:
            bar.close()
        final, bands = held_out_verdicts(trainer, ev, rs, rdir)
        tracker.log_metrics(final, step=trainer.generation)
        src = "best" if any(k.startswith("final/best/") for k in final) else "last"
        in_band = {r: bool(final.get(f"final/{src}/{r}/feat_sinkhorn_in_band", 0.0)) for r in trainer.roles}
        summary = Summary(str(rdir), rs.run_id, trainer.generation, rs.best["generation"], final, bands, in_band)
        with atomic_path(rdir / "summary.json") as tmp:
            tmp.write_text(json.dumps(summary.to_dict(), indent=2, default=str))
        tracker.log_artifact(rdir / "summary.json")
        if (rdir / "best.pt").exists():
            tracker.log_artifact(rdir / "best.pt", artifact_path="checkpoints")
        for r, ok in in_band.items():
            tracker.set_tags({f"in_band/{r}": str(ok)})
    print(f"\n[gail] done: {summary.generations} generations, run dir {rdir}")
    print(verdict_text(summary))
    if str(cfg.tracker.get("_target_", "")).endswith("MlflowTracker"):
        uri = str(cfg.tracker.uri)
        how = "`make ui` -> http://127.0.0.1:5000"
        if Path(uri.removeprefix("sqlite:///")).resolve() != (Path.cwd() / "outputs/mlflow.db").resolve():
            how += f" (this store: `.venv/bin/mlflow ui --backend-store-uri {uri}`)"
        print(f"[gail] browse the run (MLflow run {rs.run_id}): {how}")
    return summary


__all__ = ["run", "build", "stop_reason", "METRICS"]


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
