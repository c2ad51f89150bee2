"""In-run long-horizon evaluation on TRAINING-split initial states (issue "Learn the chase").

The in-run curves of :class:`ppgail.train.evaluation.Evaluator` compare windows cut from the
generation's ``train.init_steps``-step rollouts (50 by default) with expert windows. The judge of
the chase is 200 steps long (``ppgail.analysis.long_horizon``), and a policy can match the
expert for 50 steps and still lose its school by step 200 (docs/results.md, session 8). This
module measures the judge's quantity during training, so that ``best.pt`` can be selected on it
(``train.select_on=long/feat_sinkhorn``) without ever touching the validation split:

* ``train.long_eval.episodes`` distinct TRAINING windows (drawn once per run from the seed) give
  the initial states; the reference is the expert from the same states for
  ``train.long_eval.horizon`` steps (:func:`ppgail.analysis.long_horizon.reference_from`: the
  Couzin model of the expert config, or the chained expert tracks of a video expert);
* every ``train.long_eval.every`` generations the rollout policies run from those states with
  one noise stream shared by every generation (``long/policy``; common random numbers, as
  the evaluate stage's sources), and the feature half splits are the same at every generation
  (``long/features``). Two generations are then compared on the same draws, so the argmin of
  ``train.select_on`` is not picked by a lucky noise stream, equal weights score equal values,
  and re-running a generation reproduces its value;
* the encoder-free feature Sinkhorn of each role, half of the reference episodes against the
  complementary half of the policy's, ``train.long_eval.repeats`` times, over the band of the
  reference against itself (:func:`ppgail.analysis.long_horizon.feature_table`, the evaluate
  stage's computation): ``long/<role>/feat_sinkhorn``, ``long/<role>/feat_sinkhorn_band_ratio``
  and the worst role's ``long/feat_sinkhorn_band_ratio``;
* the swarm metrics and inter-group summary of the same rollouts, ``long/<metric>``, beside the
  reference's values logged once as ``long/expert/<metric>``;
* which way each role turns where the chase is decided (:func:`ppgail.analysis.flee.turn_rates`,
  the evaluate stage's ``flee`` section): on ``train.long_eval.turn_windows`` fixed TRAINING
  windows, the share of frames with the target within ``train.long_eval.turn_radius`` on which
  the deterministic action turns the expert's way (prey away from the predator, the predator
  toward its nearest prey), ``long/<role>/turn_share``, beside the dataset's own share
  ``long/expert/<role>/turn_share``. The rollout metrics can't see it: a tight school chased
  from behind "escapes" without a prey turning away (docs/results.md, session 14);
* the chase score (``long/chase_band_ratio``, :meth:`LongHorizon.chase_ratios`): for each of
  ``train.long_eval.chase_metrics`` (pursuit, escape of threatened prey, contact rate, distance
  to the nearest prey, polarization), the policy's distance from the reference's value over that
  metric's band, the reference's own half against half (:meth:`LongHorizon.metric_bands`), as
  the feature Sinkhorn's band; the score is the worst of these and of both roles' Sinkhorn
  ratios, so a value <= 1 means every one sits inside its band. ``train.select_on=long/chase``
  selects ``best.pt`` on it. The prey's Sinkhorn ratio alone can't see the school's order: it
  stayed at 0.93-1.09 for tighter and looser schools alike (docs/results.md, session 21);
* optionally a stop per role (``train.long_eval.freeze_ratio``): a role whose ratio is
  ``<= freeze_ratio`` on ``freeze_after`` evaluations in a row keeps the weights just evaluated
  for the rest of the run (:meth:`LongHorizon.to_freeze`, :meth:`ppgail.train.gail.GailTrainer.freeze`). On three
  seeds the prey's ratio reached ~1 and then drifted away again (docs/results.md, session 8):
  ES with a clipped step does not settle at the expert, so the run stops a role where its judge
  says it matches, and the other role goes on training against it.

The evaluate stage's long-horizon section is the report on held-out (validation) states; this
is its training-split twin, used for selection and curves only.
"""

from __future__ import annotations

import math

import torch

from ppgail.metrics.swarm import swarm_means
from ppgail.seeding import generator
from ppgail.sim.rollout import initial_state, policy_rollout

DISTANCE = "feat_sinkhorn"
CHASE = "chase"
SELECTABLE = (f"long/{DISTANCE}", f"long/{CHASE}")  # train.select_on values read from here


def summary(st: dict, npred: int, radius: float, contact: float) -> dict[str, float]:
    """The swarm metrics and the inter-group summary of states ``pos [E, S, A, 2]`` etc. after
    the initial frame, as the generation rollouts' ``rollout/*``."""
    from ppgail.train.evaluation import rollout_summary

    sw = swarm_means(st["pos"][:, 1:], st["heading"][:, 1:], st["present"][:, 1:], npred)
    return {**sw, **rollout_summary(st["pos"], st["heading"], st["present"], npred, radius,
                                    contact)}


class LongHorizon:
    """Long rollouts of a trainer's policies against the expert from the same training states."""

    def __init__(self, trainer, node, standardiser, radius: float, contact: float):
        self.t = trainer
        self.every = int(node.get("every", 0))
        self.horizon = int(node.get("horizon", 200))
        self.episodes = int(node.get("episodes", 16))
        self.repeats = int(node.get("repeats", 3))
        self.points = int(node.get("points", 1000))
        if self.every < 0 or self.horizon < 1 or self.episodes < 4 or self.repeats < 2:
            raise ValueError(
                "train.long_eval needs every >= 0 (0 = off), horizon >= 1, episodes >= 4 (two "
                "halves of >= 2 for the band) and repeats >= 2 (the band's sd); got "
                f"every={self.every}, horizon={self.horizon}, episodes={self.episodes}, "
                f"repeats={self.repeats}")
        sel = str(trainer.cfg.train.get("select_on", ""))
        if sel.startswith("long/") and (self.every == 0 or sel not in SELECTABLE):
            raise ValueError(
                f"train.select_on={sel} selects on the in-run long-horizon evaluation: it needs "
                f"train.long_eval.every > 0 (got {self.every}) and one of {list(SELECTABLE)}")
        self.chase_metrics = tuple(str(m) for m in (node.get("chase_metrics") or ()))
        self.chase_splits = int(node.get("chase_splits", 20))
        self.selects_chase = sel == f"long/{CHASE}"
        if self.selects_chase and not self.chase_metrics:
            raise ValueError(f"train.select_on={sel} needs train.long_eval.chase_metrics (the "
                             "metrics of the chase score), got none")
        if self.chase_metrics and self.chase_splits < 2:
            raise ValueError("train.long_eval.chase_splits must be >= 2 (half splits of the "
                             f"reference for the band's sd), got {self.chase_splits}")
        fr = node.get("freeze_ratio")
        self.freeze_ratio = None if fr is None else float(fr)
        self.freeze_after = int(node.get("freeze_after", 2))
        roles = tuple(trainer.roles)
        self.freeze_roles = tuple(str(r) for r in (node.get("freeze_roles") or roles))
        if self.freeze_ratio is not None:
            bad = [r for r in self.freeze_roles if r not in roles]
            if self.every == 0 or self.freeze_ratio <= 0 or self.freeze_after < 1 or bad:
                raise ValueError(
                    f"train.long_eval.freeze_ratio={self.freeze_ratio} stops a role on the in-run "
                    f"long-horizon ratio: it needs train.long_eval.every > 0 (got {self.every}), "
                    f"freeze_ratio > 0, freeze_after >= 1 (got {self.freeze_after}) and "
                    f"freeze_roles among this run's roles {list(roles)} (unknown: {bad})")
        self.turn_radius = float(node.get("turn_radius", 8.0))
        self.turn_windows = int(node.get("turn_windows", 128))
        if self.turn_radius <= 0 or self.turn_windows < 0:
            raise ValueError("train.long_eval needs turn_radius > 0 (arena units) and "
                             f"turn_windows >= 0 (0 = off); got turn_radius={self.turn_radius}, "
                             f"turn_windows={self.turn_windows}")
        self.std, self.radius, self.contact = standardiser, radius, contact
        self._ref = None
        self._turn_idx = None
        self._chase_band = None

    @property
    def enabled(self) -> bool:
        return self.every > 0

    @property
    def freezing(self) -> bool:
        return self.freeze_ratio is not None

    def to_freeze(self, metrics: dict, streak: dict, frozen) -> list[str]:
        """The roles to stop now, given this evaluation's ``metrics``. ``streak`` (``{role:
        evaluations in a row with ratio <= freeze_ratio}``) is updated in place; roles already
        in ``frozen`` are left alone."""
        out = []
        if not self.freezing:
            return out
        for r in self.freeze_roles:
            key = f"long/{r}/{DISTANCE}_band_ratio"
            if r in frozen or key not in metrics:
                continue
            streak[r] = streak.get(r, 0) + 1 if metrics[key] <= self.freeze_ratio else 0
            if streak[r] >= self.freeze_after:
                out.append(r)
        return out

    def due(self, gen: int, last: int) -> bool:
        return self.enabled and (gen % self.every == 0 or gen == last)

    def reference(self):
        """``(initial states, expert states, steps, note, band)``, built once; ``band`` is
        ``{(role, distance): upper edge}`` of the reference against itself (mean + 2 sd over
        the half splits)."""
        if self._ref is None:
            from ppgail.analysis.long_horizon import feature_table, reference_from

            ds = self.t.ds
            pool = ds.split["train"]
            g = generator(int(self.t.cfg.seed), "long/windows")
            idx = pool.cpu()[torch.randperm(pool.numel(), generator=g)]
            from ppgail.analysis.long_horizon import HorizonError

            try:
                idx, st, steps, note = reference_from(
                    self.t.cfg, ds, idx, self.horizon, self.episodes, self.t.device,
                    generator(int(self.t.cfg.seed), "long/expert", self.t.device))
            except HorizonError as e:
                raise ValueError(f"train.long_eval.horizon={self.horizon} on the training "
                                 f"split: {e}; lower train.long_eval.horizon or set "
                                 "train.long_eval.every=0") from None
            if steps < self.horizon:
                print(f"[gail] train.long_eval: {note}")
            band = feature_table({"expert": st}, "expert", self.std, self.repeats, self.points,
                                 generator(int(self.t.cfg.seed), "long/band"))
            upper = {(r.role, r.distance): float(r.band_upper) for r in band.itertuples()}
            self._ref = (initial_state(ds, idx, self.t.device), st, steps, note, upper)
        return self._ref

    def expert_metrics(self) -> dict:
        """The reference's own ``long/expert/<metric>`` (logged once, for the curves), with
        ``long/expert/<metric>_band`` for the chase metrics."""
        _, st, _, _, _ = self.reference()
        s = summary(st, int(self.t.ds.n_predators), self.radius, self.contact)
        out = {f"long/expert/{k}": v for k, v in s.items()}
        out.update({f"long/expert/{k}_band": b for k, (_, b) in self.metric_bands().items()})
        out.update(self.turn_shares({}, "expert"))
        return out

    def metric_bands(self) -> dict[str, tuple[float, float]]:
        """``{metric: (reference value, band)}`` of the chase metrics, built once. The band is
        mean + 2 sd, over ``chase_splits`` random half splits of the reference episodes, of
        ``|metric(half A) - metric(half B)|``: how far two expert samples of half the size lie
        apart (the scalar twin of the feature Sinkhorn's band). A metric the rollouts don't
        have (no predator, no threatened prey) is left out; when ``train.select_on=long/chase``
        every one must be there."""
        if self._chase_band is None:
            _, st, _, _, _ = self.reference()
            npred = int(self.t.ds.n_predators)
            full = summary(st, npred, self.radius, self.contact)
            missing = [m for m in self.chase_metrics if m not in full]
            if missing and self.selects_chase:
                raise ValueError(
                    f"train.long_eval.chase_metrics {missing} are not among the reference "
                    f"rollouts' metrics (train.select_on=long/{CHASE}); they have: "
                    f"{sorted(full)}")
            from ppgail.analysis.long_horizon import scalar_bands

            self._chase_band = scalar_bands(
                st, lambda x: summary(x, npred, self.radius, self.contact), self.chase_metrics,
                self.chase_splits, generator(int(self.t.cfg.seed), "long/chase_band"))
        return self._chase_band

    def chase_ratios(self, values: dict) -> dict:
        """``long/<metric>_band_ratio`` (``|policy - reference| / band``) of each chase metric in
        ``values`` (``long/<metric>``) and ``long/chase_band_ratio``: the worst of those and of
        the roles' ``long/<role>/feat_sinkhorn_band_ratio`` (a missing or NaN one counts as
        ``inf``, so a policy that loses the chase can't score well by leaving a metric empty)."""
        def finite(x: float) -> float:
            return x if math.isfinite(x) else math.inf

        out = {}
        for m, (ref, band) in self.metric_bands().items():
            dev = abs(values.get(f"long/{m}", math.nan) - ref)
            out[f"long/{m}_band_ratio"] = finite(0.0 if dev == 0 else dev / band if band > 0
                                                 else math.inf)
        if out:
            sk = [finite(values.get(f"long/{r}/{DISTANCE}_band_ratio", math.inf))
                  for r in self.t.roles]
            out[f"long/{CHASE}_band_ratio"] = max([*out.values(), *sk])
        return out

    def turn_shares(self, policies: dict, source: str) -> dict:
        """``long/<role>/turn_share`` of ``policies`` (``source="policy"``) or the dataset's own
        ``long/expert/<role>/turn_share`` (``source="expert"``) on the fixed training windows;
        ``{}`` when off (``turn_windows=0``) or without exactly one predator."""
        ds = self.t.ds
        if self.turn_windows == 0 or int(ds.n_predators) != 1:
            return {}
        from ppgail.analysis.flee import turn_rates

        if self._turn_idx is None:
            pool = ds.split["train"].cpu()
            g = generator(int(self.t.cfg.seed), "long/turn")
            self._turn_idx = pool[torch.randperm(pool.numel(), generator=g)[:self.turn_windows]]
        tab = turn_rates({"policy": policies} if policies else {}, ds, self._turn_idx,
                         [self.turn_radius])
        pre = "long/expert/" if source == "expert" else "long/"
        return {f"{pre}{r.role}/turn_share": float(r.share)
                for r in tab[tab.source == source].itertuples()}

    def evaluate(self, policies: dict) -> dict:
        """``long/*`` of ``policies`` (module docstring): the same draws at every generation."""
        from ppgail.analysis.long_horizon import feature_table

        init, ref, steps, _, band = self.reference()
        with torch.no_grad():
            ro = policy_rollout(self.t.arena, policies, init, steps,
                                generator(int(self.t.cfg.seed), "long/policy", self.t.device))
        st = {"pos": ro.pos, "heading": ro.heading, "present": ro.present}
        out = {f"long/{k}": v for k, v in
               summary(st, int(self.t.ds.n_predators), self.radius, self.contact).items()}
        tab = feature_table({"expert": ref, "policy": st}, "expert", self.std, self.repeats,
                            self.points, generator(int(self.t.cfg.seed), "long/features"),
                            band=band)
        tab = tab[(tab.source == "policy") & (tab.distance == DISTANCE)]
        worst = 0.0
        for r in tab.itertuples():
            ratio = r.mean / r.band_upper if r.band_upper > 0 else math.inf
            out[f"long/{r.role}/{DISTANCE}"] = float(r.mean)
            out[f"long/{r.role}/{DISTANCE}_band_upper"] = float(r.band_upper)
            out[f"long/{r.role}/{DISTANCE}_band_ratio"] = float(ratio)
            worst = max(worst, ratio)
        if len(tab):
            out[f"long/{DISTANCE}_band_ratio"] = worst
        out.update(self.chase_ratios(out))
        out.update(self.turn_shares(policies, "policy"))
        return out


def long_sustained(history: list[tuple[int, dict]], roles, num_generations: int,
                   tail: float = 0.2) -> dict:
    """``final/long_sustained/<role>/feat_sinkhorn``: the fraction of the in-run long-horizon
    evaluations in the last ``tail`` of the generations whose ratio to their band is <= 1
    (NaN when none ran there)."""
    start = num_generations * (1.0 - tail)
    out = {}
    for r in roles:
        key = f"long/{r}/{DISTANCE}_band_ratio"
        vals = [m[key] for g, m in history if g >= start and key in m]
        out[f"final/long_sustained/{r}/{DISTANCE}"] = (
            sum(v <= 1.0 for v in vals) / len(vals) if vals else math.nan)
    return out
