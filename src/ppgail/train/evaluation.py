"""What a GAIL run is judged by, during training and at its end (thesis §4.6, issue
"Measure what the policies learned, honestly").

* **In-run curves** (:meth:`Evaluator.evaluate`, every ``train.performance_eval`` generations):
  the thesis' metrics, MMD on the flattened state windows and Sinkhorn on the frozen encoder's
  transition embeddings, and the encoder-free distances (``feat_sinkhorn``, ``feat_energy``
  on the fixed transition features of ``ppgail.metrics.transition_features``, standardised
  with the expert training split), between one batch of the generation's policy windows and
  one batch of expert windows of the TRAINING split. Every generation also logs the
  inter-group metrics of its rollout (``rollout/pursuit_alignment_mean``, ...;
  ``ppgail.metrics.intergroup``). The band of each metric is the §4.6 Monte-Carlo
  baseline: the same metric between two disjoint expert batches of the same size
  (``train.baseline_mc`` repeats), ``upper = mean + 2 sd``.
* **Held-out final verdicts** (:meth:`Evaluator.held_out`): the policies are rolled out from
  initial states of the VALIDATION split, ``train.final_batches`` (>= 10) times with fresh
  batches, and compared with validation expert windows; the band comes from validation
  expert-vs-expert batches of the same batch size. "In band" means the held-out *mean* is at or
  below the band's upper edge — never the minimum of noisy evaluations.
* **Sustained** (:func:`sustained`): the fraction of in-run evaluations in the last 20 % of
  generations that sit inside the band.

* **Long horizon** (``train.long_eval``, :mod:`ppgail.train.long_eval`): every
  ``train.long_eval.every`` generations, the feature Sinkhorn of ``horizon``-step rollouts from
  training-split states against the expert from the same states, ``long/*``.

The best checkpoint is *selected* on the in-run training-split evaluations
(``train.select_on``, default the encoder-free ``feat_sinkhorn``: the worst role's value over
its band's upper edge; ``long/feat_sinkhorn`` selects on the long-horizon one); its reported
values are the held-out ones, measured on batches that played no part in the selection.
"""

from __future__ import annotations

import math

import torch

from ppgail.metrics import distribution as dist
from ppgail.metrics import intergroup
from ppgail.metrics import transition_features as tf
from ppgail.seeding import generator
from ppgail.sim.rollout import Collected, Windows

METRICS = ("mmd", "sinkhorn", "feat_sinkhorn", "feat_energy")


def rollout_summary(pos, heading, present, npred: int, radius: float, contact: float) -> dict:
    """The inter-group summary of a rollout's states ``[E, S, A, ...]`` after the initial frame
    (``ppgail.metrics.intergroup``), entries without a value (NaN) left out."""
    s = intergroup.intergroup_summary(pos[:, 1:], heading[:, 1:], present[:, 1:], npred, radius,
                                      contact)
    return {k: v for k, v in s.items() if not math.isnan(v)}


class Evaluator:
    """Distribution metrics of a :class:`ppgail.train.gail.GailTrainer`'s policies."""

    def __init__(self, trainer, split: str = "train", n_eval: int | None = None):
        self.t = trainer
        self.split = split
        self.idx = trainer.ds.split[split]
        self.n_eval = int(n_eval or trainer.n_eval)
        self.mmd_bw: dict[str, float] = {}
        self.baseline: dict[str, dict[str, dist.Baseline]] = {}
        ecfg = trainer.cfg.evaluate
        self.k = int(ecfg.get("feature_k", 3))
        self.points = int(ecfg.get("feature_points", 2000))
        self.std = tf.fit_standardiser(trainer.ds, self.k, bool(ecfg.get("feature_headings", False)))
        self.radius, self.contact = intergroup.configured_radii(trainer.cfg, trainer.ds)
        from ppgail.train.long_eval import LongHorizon

        self.long = LongHorizon(trainer, trainer.cfg.train.get("long_eval") or {}, self.std,
                                self.radius, self.contact)

    # -- one comparison ------------------------------------------------------------------
    def metric_pair(self, role: str, ew: Windows, pw: Windows, g: torch.Generator,
                    es: dict | None = None, ps: dict | None = None) -> dict:
        """The thesis' metrics of one expert and one policy batch of ``role``; with raw states
        ``es``/``ps`` (``{"pos", "heading", "present"}``) also the encoder-free distances."""
        a_e = dist.pick_agents(ew.agent_mask, g)
        a_p = dist.pick_agents(pw.agent_mask, g)
        xe = dist.window_samples(ew.x, ew.mask, a_e)
        xp = dist.window_samples(pw.x, pw.mask, a_p)
        if role not in self.mmd_bw:  # fixed for the whole run, so every value uses one kernel
            bw = self.t.cfg.train.get("mmd_bandwidth")
            self.mmd_bw[role] = dist.median_bandwidth(xe, xe) if bw is None else float(bw)
        mmd = dist.mmd_rbf(xe, xp, self.mmd_bw[role])
        blur = float(self.t.cfg.train.get("sinkhorn_blur", 0.05))
        sk = dist.sinkhorn(
            dist.embedding_samples(self.t.encode(role, ew), a_e),
            dist.embedding_samples(self.t.encode(role, pw), a_p),
            blur,
        )
        out = {"mmd": mmd, "sinkhorn": sk}
        if es is not None and ps is not None:
            out.update(tf.feature_distance(role, es, ps, self.std, g, self.points))
        return out

    def expert_states(self, local: torch.Tensor) -> dict:
        w = self.idx[local.to(self.idx.device)].to(self.t.ds.pos.device)
        ds = self.t.ds
        return {"pos": ds.pos[w].float(), "heading": ds.heading[w].float(), "present": ds.present[w]}

    @staticmethod
    def policy_states(col: Collected) -> dict:
        return {"pos": col.pos, "heading": col.heading, "present": col.present}

    def rollout_metrics(self, col: Collected) -> dict:
        """Inter-group metrics of a collected rollout: ``rollout/<name>``."""
        s = rollout_summary(col.pos, col.heading, col.present, int(self.t.ds.n_predators),
                            self.radius, self.contact)
        return {f"rollout/{k}": v for k, v in s.items()}

    def expert(self, role: str, local: torch.Tensor) -> Windows:
        """Expert windows at positions ``local`` of this evaluator's split."""
        return self.t.expert_windows(role, self.idx[local.to(self.idx.device)])

    # -- §4.6 band ---------------------------------------------------------------------------
    def compute_baseline(self) -> dict:
        """The metrics between two disjoint random expert batches of ``n_eval`` windows of this
        split, ``train.baseline_mc`` times: ``{role: {metric: Baseline}}``. The MMD bandwidth
        (median heuristic on the first expert batch, or ``train.mmd_bandwidth``) is fixed here."""
        g = generator(int(self.t.cfg.seed), f"eval/{self.split}/baseline")
        out = {}
        for r in self.t.roles:
            def metric(a, b, r=r):
                return self.metric_pair(r, self.expert(r, a), self.expert(r, b), g,
                                        self.expert_states(a), self.expert_states(b))

            out[r] = dist.mc_baseline(metric, int(self.idx.numel()), self.n_eval,
                                      int(self.t.cfg.train.baseline_mc), g)
        self.baseline = out
        return out

    # -- in-run curve ------------------------------------------------------------------------
    def evaluate(self, col: Collected, g: torch.Generator | None = None) -> dict:
        """``eval/<role>/<metric>`` of one policy batch against one expert batch, and
        ``eval/<metric>_band_ratio`` (the worst role's value over its band's upper edge)."""
        g = g or self.t.g_cpu
        if not self.baseline:
            self.compute_baseline()
        metrics, worst = {}, {}
        for r in self.t.roles:
            e_local = torch.randperm(int(self.idx.numel()), generator=g)[: self.n_eval]
            p_idx = torch.randperm(len(col.windows[r]), generator=g)[: self.n_eval]
            pw = col.windows[r].index(p_idx.to(col.windows[r].x.device))
            vals = self.metric_pair(r, self.expert(r, e_local), pw, g,
                                    self.expert_states(e_local), self.policy_states(col))
            for k, v in vals.items():
                metrics[f"eval/{r}/{k}"] = v
                up = self.baseline[r][k].upper
                ratio = v / up if up > 0 else math.inf
                worst[k] = max(worst.get(k, 0.0), ratio)
        for k, v in worst.items():
            metrics[f"eval/{k}_band_ratio"] = v
        return metrics

    # -- held-out verdicts -------------------------------------------------------------------
    def held_out(self, policies: dict, batches: int, name: str) -> dict:
        """Roll ``policies`` from this split's initial states ``batches`` times (fresh draws each
        time) and score each against a fresh expert batch: ``{role: {metric: [values]}}``."""
        g_cpu = generator(int(self.t.cfg.seed), f"final/{name}/sampling")
        g_dev = generator(int(self.t.cfg.seed), f"final/{name}/noise", self.t.device)
        out = {r: {k: [] for k in METRICS} for r in self.t.roles}
        for _ in range(batches):
            col = self.t.collect_policy(policies, split=self.split, g_cpu=g_cpu, g_dev=g_dev)
            for r in self.t.roles:
                n = min(self.n_eval, len(col.windows[r]))
                e_local = torch.randperm(int(self.idx.numel()), generator=g_cpu)[:n]
                p_idx = torch.randperm(len(col.windows[r]), generator=g_cpu)[:n]
                pw = col.windows[r].index(p_idx.to(col.windows[r].x.device))
                vals = self.metric_pair(r, self.expert(r, e_local), pw, g_cpu,
                                        self.expert_states(e_local), self.policy_states(col))
                for k, v in vals.items():
                    out[r][k].append(float(v))
        return out

    # -- is the critic's input informative? -------------------------------------------------
    def embedding_spread(self, n: int = 256) -> dict:
        """``{role: mean over embedding dims of the std of the frozen encoder's expert
        transition embeddings}`` on up to ``n`` windows of this split. VICReg drives each
        dim's std towards 1 (§4.2.2); near 0 the encoder is collapsed, every window maps to
        the same point and a critic on the embedding (``critic.input=embedding``) cannot tell
        expert from policy (docs/results.md "Sanity": gap 0.000 on a collapsed encoder)."""
        g = generator(int(self.t.cfg.seed), f"eval/{self.split}/spread")
        local = torch.randperm(int(self.idx.numel()), generator=g)[:n]
        from ppgail.train.gail import valid_transitions

        out = {}
        for r in self.t.roles:
            w = self.expert(r, local)
            z = self.t.encode(r, w)                                    # [B, T-1, A, D]
            valid = valid_transitions(w.agent_mask).to(z.device)
            out[r] = float(z[valid].std(0).mean()) if int(valid.sum()) > 1 else math.nan
        return out

    def state_dict(self) -> dict:
        return {"mmd_bw": dict(self.mmd_bw),
                "baseline": {r: {k: b.__dict__ for k, b in d.items()} for r, d in self.baseline.items()}}

    def load_state_dict(self, s: dict) -> None:
        self.mmd_bw = dict(s.get("mmd_bw", {}))
        self.baseline = {r: {k: dist.Baseline(**b) for k, b in d.items()} for r, d in s.get("baseline", {}).items()}


def sustained(history: list[tuple[int, dict]], key: str, upper: float, num_generations: int,
              tail: float = 0.2) -> float:
    """Fraction of the evaluations of ``key`` in the last ``tail`` of the generations whose
    value is ``<= upper``; NaN when none was evaluated there."""
    start = num_generations * (1.0 - tail)
    vals = [m[key] for g, m in history if g >= start and key in m]
    if not vals:
        return math.nan
    return sum(v <= upper for v in vals) / len(vals)


def verdicts(held: dict, band: dict, history: list[tuple[int, dict]], train_band: dict,
             num_generations: int, prefix: str) -> dict:
    """``final/<prefix>/<role>/<metric>_mean|_std|_in_band|_sustained`` from held-out values
    ``held = {role: {metric: [values]}}``, the held-out band ``band = {role: {metric:
    Baseline}}`` and the in-run ``history`` judged against the training-split ``train_band``."""
    out = {}
    for r, d in held.items():
        for k, vals in d.items():
            t = torch.tensor(vals, dtype=torch.float64)
            mean = float(t.mean()) if len(vals) else math.nan
            std = float(t.std(unbiased=True)) if len(vals) > 1 else math.nan
            up = band[r][k].upper
            base = f"final/{prefix}/{r}/{k}"
            out[f"{base}_mean"] = mean
            out[f"{base}_std"] = std
            out[f"{base}_band_upper"] = up
            out[f"{base}_in_band"] = float(mean <= up)
            out[f"{base}_sustained"] = sustained(history, f"eval/{r}/{k}", train_band[r][k].upper,
                                                 num_generations)
    return out
