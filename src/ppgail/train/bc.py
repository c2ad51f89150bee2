"""Behavioural-cloning pretraining of a modular policy, thesis §4.5 ("BC-pretraining").

Target: the expert action (the dataset's last channel, the heading change scaled to
[0, 1]); prediction: the policy's deterministic output ``sigmoid(sum_i w_i mu_i)`` (the
attention-aggregated mean, no sampling: "a stable, deterministic pretraining target"; with
``policy.squash=clip`` the clamp of :func:`ppgail.models.policy.squash` instead of the sigmoid).
Loss: MSE over the present focal agents (``agent_mask``; non-finite targets are skipped
too; with ``policy.squash=clip`` the training loss and ``train_mse`` are the censored squared
error of :func:`frame_loss`, ``val_mse`` the action's plain MSE). Adam (``bc.lr``), minibatches
of ``bc.batch_size`` *windows*, early stopping with patience ``bc.patience`` on the validation
MSE, best weights restored.

Reported: ``bc/<role>/train_mse`` and ``bc/<role>/val_mse`` per epoch, and
``bc/<role>/baseline_mse``: the validation MSE of the constant action equal to the mean
training action (what a policy that ignores its inputs would reach). With one predator,
``bc/<role>/val_turn_share`` per epoch too: the share of validation frames near the target
(``train.long_eval.turn_radius``) on which the role turns the expert's way
(``ppgail.analysis.flee``), beside ``bc/<role>/expert_turn_share``; after training,
:func:`turn_check` warns for a role nearer chance than the expert, there and on every load
of a cached BC (``ppgail.stages.inputs.bc_policies``). ``bc.turn_wait`` lets a role whose
best epoch fails that check train on past its stop until an epoch passes (:func:`fit_bc`).
``bc.attack_warmup`` trains a role at a higher attack share (``bc.attack_warmup_share``)
from the first epoch until its turn check first passes, then at ``bc.attack_share``: the
flee's plateau is short then (:func:`fit_bc`).

The expert action of a focal agent is read from the row of its first present neighbour
(the dataset zeroes every channel of masked rows, the action included); a focal agent
without any present neighbour is skipped (the policy's action is then fixed at 0.5).

* :func:`fit_bc`: one policy on tensors (tests, notebooks);
* :func:`train_bc`: one policy per role of an expert dataset, saved to ``paths.bc``
  (the ``bc`` stage and the ``bc_pretrain`` stabiliser);
* :func:`load_bc`: the saved policies, checked against the dataset's feature layout.
"""

from __future__ import annotations

import copy
import logging
import math
from dataclasses import dataclass, field

import torch
from tqdm.auto import tqdm

from ppgail.config import per_role
from ppgail.models.critic import stratum_weights
from ppgail.models.policy import ModularPolicy, censored_sq_err
from ppgail.seeding import build_module
from ppgail.seeding import generator as named_generator
from ppgail.train.bc_noise import censored_log_likelihood, fit_noise
from ppgail.train.stratify import window_attack_frames

log = logging.getLogger(__name__)


@dataclass
class BCResult:
    best_val_mse: float
    baseline_mse: float
    train_mean_action: float
    best_epoch: int
    epochs: int
    history: list[dict[str, float]] = field(default_factory=list)
    converged: bool = True    # early stopping fired; False: stopped at bc.max_epochs, still improving
    waited: int = 0           # bc.turn_wait: epochs trained past the stop, waiting for the turn check
    wait_passed: bool | None = None  # the kept epoch passes the turn check (None: no wait asked)
    warmup: int = 0           # bc.attack_warmup: epochs trained at the warmup share
    warmup_passed: bool | None = None  # the turn check passed within them (None: no warmup asked)

    @property
    def best_row(self) -> dict[str, float]:
        """The history row of the best epoch: ``val_mse`` (plain) and, with ``bc.attack_share``
        (where ``best_val_mse`` is the stratified criterion), ``val_attack_mse`` / ``val_rest_mse``."""
        return next((r for r in self.history if r["epoch"] == self.best_epoch), {})


def target_actions(x: torch.Tensor, mask: torch.Tensor,
                   agent_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Expert action ``[B, T, A]`` (last channel of ``x [B, T, A, N, F+1]``, read at the
    first present neighbour) and its validity (focal present, a neighbour present, finite)."""
    first = mask.to(torch.uint8).argmax(dim=-1, keepdim=True)  # [B, T, A, 1]
    target = x[..., -1].gather(-1, first)[..., 0]
    valid = agent_mask & mask.any(dim=-1) & torch.isfinite(target)
    return torch.nan_to_num(target), valid


BC_LOSSES = ("mse", "nll", "tobit")


def frame_loss(policy, x: torch.Tensor, mask: torch.Tensor, target: torch.Tensor,
               loss: str = "mse", censored: bool = False, scale: float | None = None) -> torch.Tensor:
    """Per-frame BC loss ``[B, T, A]`` of ``policy`` on states ``x`` (no action channel):
    ``mse`` (the thesis) the squared error of the deterministic action; ``nll`` minus the
    log-likelihood of the expert action under the policy's own action law, censored at the
    bounds (:func:`ppgail.train.bc_noise.censored_log_likelihood`): mean, noise and attention
    are fitted together. On the Couzin predator-prey expert it explains the prey's turns at
    the limit with a large noise, and the sampled prey turn at random (docs/training.md).

    ``censored`` (the training loss): with ``policy.squash=clip`` the ``mse`` is taken on the
    pre-clip action (:func:`ppgail.models.policy.censored_sq_err`), so a prediction beyond the
    wrong bound still has a gradient; the validation MSE (``censored=False``) is the action's.

    ``tobit``: minus the censored log-likelihood of the expert action under
    ``squash(N(loc, scale))`` with the noise ``scale`` *fixed* (the one GAIL will act with,
    ``train.start_scale``), so only the mean is fitted: inside the bounds it is the squared error
    of the pre-squash action over ``2 scale^2``; at a bound, ``-log P(a beyond it)``, which
    pushes the mean beyond the bound until the noise rarely pulls the action back inside.
    That is the maximum-likelihood mean of a Couzin turn (a desired turn, clipped at
    ``env.max_turn``) under a known noise; ``nll`` fits the noise too and explains the bounds
    with it instead."""
    head = getattr(policy, "squash", "sigmoid")  # any module with the policy's call works
    if loss == "mse":
        if censored and head == "clip":
            loc, _ = policy.distribution(x, mask)
            return censored_sq_err(loc, target, head)
        return (policy(x, mask, deterministic=True) - target) ** 2
    if loss == "nll":
        loc, sd = policy.distribution(x, mask)
        return -censored_log_likelihood(loc, sd, target, squash=head)
    if loss == "tobit":
        if scale is None or not float(scale) > 0:
            raise ValueError(f"bc.loss=tobit needs a positive noise scale, got {scale!r}")
        loc, _ = policy.distribution(x, mask)
        return -censored_log_likelihood(loc, torch.full_like(loc, float(scale)), target,
                                        squash=head)
    raise ValueError(f"bc.loss must be one of {list(BC_LOSSES)}, got {loss!r}")


def window_chunks(b: torch.Tensor, per_chunk: int):
    """Window indices ``b`` in chunks of ``per_chunk`` (views)."""
    return b.split(per_chunk) if len(b) > per_chunk else (b,)


def _sq_err_sum(policy, x, mask, agent_mask, idx, per_chunk, attack=None,
                loss: str = "mse", scale: float | None = None) -> tuple[float, int] | dict:
    """Sum of the per-frame ``loss`` (squared errors by default) and count over windows
    ``idx`` (no grad); with ``attack`` (an :class:`AttackFrames`) the sums and counts of the
    attack frames and the others."""
    total, count = [0.0, 0.0], [0, 0]
    with torch.no_grad():
        for b in window_chunks(idx, per_chunk):
            xb, mb = x[b], mask[b]
            target, valid = target_actions(xb, mb, agent_mask[b])
            se = frame_loss(policy, xb[..., :-1], mb, target, loss, scale=scale)
            att = attack.frames(xb, mb) if attack is not None else torch.zeros_like(valid)
            for k, part in enumerate((valid & att, valid & ~att)):
                total[k] += float(se[part].sum())
                count[k] += int(part.sum())
    if attack is None:
        return total[1], count[1]
    return {"attack": (total[0], count[0]), "rest": (total[1], count[1])}


@dataclass
class AttackFrames:
    """``bc.attack_share``: the BC loss stratified over attack frames of a role (predator within
    ``radius`` arena units, :func:`ppgail.train.stratify.window_attack_frames`), ``share`` of
    the weight on them (the same stratified mean as ``trainer.stratify.bc_share``).

    ``warmup_epochs`` / ``warmup_share`` (``bc.attack_warmup`` / ``bc.attack_warmup_share``):
    the minibatch loss puts ``warmup_share`` on the attack frames until the first epoch that
    passes the turn check, for at most ``warmup_epochs`` epochs, then ``share``
    (:func:`fit_bc`). The early-stopping criterion is always the ``share`` mix."""

    share: float
    radius: float
    dist_scale: float
    role: str
    warmup_epochs: int = 0
    warmup_share: float = 0.9

    def frames(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return window_attack_frames(x, mask, self.role, 1, self.radius, self.dist_scale)

    def mix(self, parts: dict) -> float:
        """The stratified MSE from :func:`_sq_err_sum`'s parts (the plain MSE when a part is empty)."""
        (sa, na), (sr, nr) = parts["attack"], parts["rest"]
        if not na or not nr:
            return (sa + sr) / max(na + nr, 1)
        return self.share * sa / na + (1.0 - self.share) * sr / nr


def fit_bc(
    policy: ModularPolicy,
    x: torch.Tensor,
    mask: torch.Tensor,
    agent_mask: torch.Tensor,
    train_idx: torch.Tensor,
    val_idx: torch.Tensor | None,
    lr: float = 1e-3,
    batch_size: int = 64,
    max_epochs: int = 500,
    patience: int = 10,
    role: str = "prey",
    tracker=None,
    generator: torch.Generator | None = None,
    progress: bool = True,
    chunk_rows: int = 16384,
    attack: AttackFrames | None = None,
    loss: str = "mse",
    epoch_metrics=None,
    wait: int = 0,
    wait_for=None,
    tobit_scale: float | None = None,
) -> BCResult:
    """Fit ``policy`` (in place) to the expert actions; see the module docstring.

    ``x [B, T, A, N, F+1]`` is the dataset tensor (state channels + action last),
    ``mask [B, T, A, N]``, ``agent_mask [B, T, A]``. When ``val_idx`` is empty the
    training MSE drives early stopping (a warning in the tqdm description).

    Each minibatch is evaluated in chunks of about ``chunk_rows`` neighbour rows with the
    gradient accumulated (the same gradient as one pass over the minibatch, with the
    activations of a chunk kept in cache: ~2.7x faster on CPU for 33 x 32 agents).

    ``attack`` (``bc.attack_share``): each minibatch's loss is ``share * MSE(attack frames) +
    (1 - share) * MSE(the others)`` (the plain MSE for a minibatch holding one kind), and
    early stopping follows the same stratified validation MSE; ``val_mse`` stays the plain one,
    ``val_attack_mse`` / ``val_rest_mse`` are logged beside it.

    ``loss`` (``bc.loss``): ``mse`` (the thesis), ``nll`` or ``tobit`` (:func:`frame_loss`;
    ``tobit`` at the fixed noise ``tobit_scale``); with ``nll`` or ``tobit`` the minibatch loss,
    the early-stopping criterion and ``best_val_mse`` are the (stratified) negative
    log-likelihood (``val_nll`` / ``val_tobit``), and ``val_mse`` stays the deterministic
    action's MSE.

    ``wait`` / ``wait_for`` (``bc.turn_wait``): when the best epoch's history row fails
    ``wait_for(row)`` once the loop stops (patience or ``max_epochs``), training goes on from
    the last epoch's weights for at most ``wait`` more epochs, patience aside, and stops at the
    first epoch whose row passes; that epoch's weights are kept. If none passes, the best
    epoch's weights are kept (the wait's epochs included). ``waited`` / ``wait_passed`` report it.

    ``attack.warmup_epochs`` (``bc.attack_warmup``): the prey's flee is a plateau, then a jump
    (the validation turn share sits near 0.46 for 5 to over 60 epochs, then rises to the
    expert's 0.9 within a few; docs/results.md, session 24), and a higher share on the few
    attack frames shortens the plateau. From the first epoch the minibatch loss puts
    ``attack.warmup_share`` on the attack frames, until the first epoch whose row passes
    ``wait_for`` (the turn check; required) or ``warmup_epochs`` epochs, then ``attack.share``.
    Those epochs count towards ``max_epochs``; patience does not count during them; the
    criterion (best epoch, early stopping) is the ``attack.share`` mix throughout. Each row then
    holds its ``train_attack_share``; ``warmup`` / ``warmup_passed`` report it.
    """
    if loss not in BC_LOSSES:
        raise ValueError(f"bc.loss must be one of {list(BC_LOSSES)}, got {loss!r}")
    if loss == "tobit" and not (tobit_scale is not None and float(tobit_scale) > 0):
        raise ValueError(f"BC ({role}): bc.loss=tobit fits the mean under the noise GAIL starts "
                         f"from and needs train.start_scale for {role} (a positive pre-squash "
                         f"scale, e.g. train.start_scale={{{role}: 0.5}}), got {tobit_scale!r}")
    if x.shape[-1] != policy.in_features + 1:
        raise ValueError(
            f"BC expects the dataset tensor [B, T, A, N, {policy.in_features}+1] (state "
            f"channels + action last), got {tuple(x.shape)}"
        )
    dev = next(policy.parameters()).device
    x, mask, agent_mask = x.to(dev), mask.to(dev), agent_mask.to(dev)
    train_idx = train_idx.to(dev)
    val_idx = val_idx.to(dev) if val_idx is not None and len(val_idx) else None
    if int(batch_size) < 1 or int(max_epochs) < 1 or int(patience) < 1:
        raise ValueError(
            f"BC ({role}): bc.batch_size, bc.max_epochs and bc.patience must be integers >= 1, "
            f"got {batch_size}, {max_epochs}, {patience}"
        )
    if int(wait) < 0:
        raise ValueError(f"BC ({role}): bc.turn_wait must be an integer >= 0 (epochs), got {wait}")
    warming = attack is not None and int(attack.warmup_epochs) > 0
    if warming and wait_for is None:
        raise ValueError(f"BC ({role}): bc.attack_warmup needs the turn check (a predator-prey "
                         "expert with one predator) to end the warmup; set bc.attack_warmup: null")
    bs = int(batch_size)
    per_chunk = max(1, int(chunk_rows) // max(1, x[0, ..., 0].numel()))  # windows per chunk

    tgt, ok = target_actions(x[train_idx], mask[train_idx], agent_mask[train_idx])
    if not ok.any():
        raise ValueError(f"BC ({role}): the training split has no present focal agent")
    mean_action = float(tgt[ok].mean())
    eval_idx = val_idx if val_idx is not None else train_idx
    et, eok = target_actions(x[eval_idx], mask[eval_idx], agent_mask[eval_idx])
    baseline = float(((et[eok] - mean_action) ** 2).mean())

    opt = torch.optim.Adam(policy.parameters(), lr=float(lr))

    def run_epoch(epoch: int, share: float | None = None) -> tuple[dict[str, float], float]:
        """One pass over the training windows (``share`` on the attack frames, by default
        ``attack.share``), then the validation row and the criterion."""
        share = attack.share if attack is not None and share is None else share
        policy.train()
        perm = train_idx[torch.randperm(len(train_idx), generator=generator).to(dev)]
        se, n = 0.0, 0
        for s in range(0, len(perm), bs):
            b = perm[s:s + bs]
            _, valid = target_actions(x[b], mask[b], agent_mask[b])
            n_valid = int(valid.sum())
            if n_valid == 0:
                continue
            weights = None  # bc.attack_share: per-frame weights of the minibatch's stratified mean
            if attack is not None:
                weights = stratum_weights(valid, attack.frames(x[b], mask[b]), share)
            opt.zero_grad(set_to_none=True)
            chunks = window_chunks(b, per_chunk)
            w_chunks = (None,) * len(chunks) if weights is None else window_chunks(weights, per_chunk)
            for c, wc in zip(chunks, w_chunks, strict=True):  # the minibatch's gradient, chunk by chunk
                xb, mb = x[c], mask[c]
                target, valid = target_actions(xb, mb, agent_mask[c])
                sq = frame_loss(policy, xb[..., :-1], mb, target, loss, censored=True,
                                scale=tobit_scale)
                sq = torch.where(valid, sq, torch.zeros((), dtype=sq.dtype, device=sq.device))
                err = sq[valid].sum()
                if wc is None:
                    (err / n_valid).backward()
                else:
                    (sq * wc.to(sq.dtype)).sum().backward()
                se += float(err.detach())
            opt.step()
            n += n_valid
        policy.eval()
        train_mse = se / max(n, 1)
        row = {"epoch": epoch, ("train_mse" if loss == "mse" else f"train_{loss}"): train_mse}
        if attack is not None and int(attack.warmup_epochs) > 0:
            row["train_attack_share"] = share
        if attack is None:
            vs, vn = _sq_err_sum(policy, x, mask, agent_mask, eval_idx, per_chunk)
            row["val_mse"] = crit = vs / max(vn, 1)
        else:
            parts = _sq_err_sum(policy, x, mask, agent_mask, eval_idx, per_chunk, attack)
            (sa, na), (sr, nr) = parts["attack"], parts["rest"]
            row.update(val_mse=(sa + sr) / max(na + nr, 1), val_attack_mse=sa / max(na, 1),
                       val_rest_mse=sr / max(nr, 1))
            crit = attack.mix(parts)
        if loss != "mse":  # bc.loss=nll|tobit: stop on the (stratified) validation NLL
            if attack is None:
                ls, ln = _sq_err_sum(policy, x, mask, agent_mask, eval_idx, per_chunk, loss=loss,
                                     scale=tobit_scale)
                row[f"val_{loss}"] = crit = ls / max(ln, 1)
            else:
                crit = attack.mix(_sq_err_sum(policy, x, mask, agent_mask, eval_idx, per_chunk,
                                              attack, loss, tobit_scale))
                row[f"val_{loss}"] = crit
        if epoch_metrics is not None:  # e.g. the validation turn share (ppgail.analysis.flee.epoch_share)
            with torch.no_grad():
                row.update(epoch_metrics(policy))
        history.append(row)
        if tracker is not None:
            tracker.log_metrics({f"bc/{role}/{k}": v for k, v in row.items() if k != "epoch"}, step=epoch)
        bar.set_postfix(train=f"{train_mse:.4f}", val=f"{row['val_mse']:.4f}", base=f"{baseline:.4f}")
        return row, crit

    best = math.inf
    best_state = copy.deepcopy(policy.state_dict())
    best_epoch, since = -1, 0
    history: list[dict[str, float]] = []
    desc = f"BC {role}" + ("" if val_idx is not None else " (no val split: early stop on train)")
    bar = tqdm(range(int(max_epochs)), desc=desc, disable=not progress, leave=False)
    epoch = -1
    warmup, warmup_passed = 0, (False if warming else None)
    for epoch in bar:
        warm = warming and warmup < int(attack.warmup_epochs)
        row, crit = run_epoch(epoch, attack.warmup_share if warm else None)
        if warm:  # bc.attack_warmup: ends at the first epoch that passes the turn check
            warmup += 1
            if wait_for(row):
                warming, warmup_passed = False, True
                log.info("BC %s: the turn check passed at epoch %d of the attack warmup "
                         "(bc.attack_warmup_share=%g); bc.attack_share=%g from here", role,
                         epoch + 1, attack.warmup_share, attack.share)
        if crit < best - 1e-12:
            best, best_epoch, since = crit, epoch, 0
            best_state = copy.deepcopy(policy.state_dict())
        else:
            since = 0 if warm else since + 1  # patience counts after the warmup only
        if since >= int(patience):
            break
    if warmup_passed is False:
        log.warning("BC %s: the turn check did not pass in the %d epochs of the attack warmup "
                    "(share %g, bc.attack_warmup=%d)", role, warmup, attack.warmup_share,
                    int(attack.warmup_epochs))
    converged = since >= int(patience)
    if not converged:
        log.warning("BC %s stopped at bc.max_epochs=%d before early stopping (patience %d): its "
                    "validation criterion was still falling (best epoch %d of %d). A larger "
                    "bc.max_epochs trains it to convergence (docs/training.md).", role,
                    int(max_epochs), int(patience), best_epoch + 1, epoch + 1)
    waited, passed = 0, None
    if int(wait) > 0 and wait_for is not None and best_epoch >= 0:
        passed = bool(wait_for(history[best_epoch]))
        if not passed:  # bc.turn_wait: train on until an epoch passes, keep that epoch's weights
            bar = tqdm(range(epoch + 1, epoch + 1 + int(wait)), desc=f"{desc} (waiting for the turn)",
                       disable=not progress, leave=False)
            for epoch in bar:
                row, crit = run_epoch(epoch)
                waited += 1
                if wait_for(row):
                    passed, best, best_epoch = True, crit, epoch
                    best_state = copy.deepcopy(policy.state_dict())
                    break
                if crit < best - 1e-12:  # none passes: the best epoch, the wait's included
                    best, best_epoch = crit, epoch
                    best_state = copy.deepcopy(policy.state_dict())
            if passed:
                log.info("BC %s: the turn check passed at epoch %d, after %d epochs past the stop "
                         "(bc.turn_wait=%d); that epoch's weights are kept", role, best_epoch + 1,
                         waited, int(wait))
            else:
                log.warning("BC %s: the turn check still fails after bc.turn_wait=%d more epochs; "
                            "the best validation epoch's weights are kept (epoch %d)", role,
                            int(wait), best_epoch + 1)
    policy.load_state_dict(best_state)
    policy.eval()
    if tracker is not None:
        tracker.log_metrics({f"bc/{role}/baseline_mse": baseline,
                             f"bc/{role}/best_val_mse": best}, step=max(epoch, 0))
        if passed is not None:
            tracker.log_metrics({f"bc/{role}/turn_wait_epochs": waited}, step=max(epoch, 0))
        if warmup_passed is not None:
            tracker.log_metrics({f"bc/{role}/warmup_epochs": warmup}, step=max(epoch, 0))
    return BCResult(best_val_mse=best, baseline_mse=baseline, train_mean_action=mean_action,
                    best_epoch=best_epoch, epochs=epoch + 1, history=history, converged=converged,
                    waited=waited, wait_passed=passed, warmup=warmup, warmup_passed=warmup_passed)


class BCPolicies(dict):
    """``{role: ModularPolicy}`` with the per-role :class:`BCResult` in ``.results`` and, with
    ``bc.fit_noise``, the per-role :class:`ppgail.train.bc_noise.NoiseFit` fields in ``.noise``."""

    results: dict[str, BCResult]
    noise: dict[str, dict]
    turns: dict[str, dict]   # turn_check: {role: {share, expert, frames, radius, learned}}


def role_epochs(max_epochs, role: str) -> int:
    """``bc.max_epochs`` of ``role``: one integer for every role, or a per-role mapping
    (``{predator: 500, prey: 30}``; a role it does not name gets the default 500). The lone
    predator's epochs cost about 1/30 of the 32 prey's, so it can train to convergence."""
    return int(per_role(max_epochs, role, 500))


def turn_wait(bc_cfg, role: str, checked: bool = True) -> int:
    """``bc.turn_wait`` of ``role`` (one integer or per role; null = 0): how many epochs past
    its stop the role's BC may train on while its turn check fails (:func:`fit_bc`'s ``wait``).
    It needs the check (one predator): asked for without it, an error names the field."""
    wait = per_role(bc_cfg.get("turn_wait"), role, 0)
    wait = 0 if wait is None else wait
    if isinstance(wait, bool) or not isinstance(wait, int) or wait < 0:
        raise ValueError(f"bc.turn_wait = {wait!r} for {role}: expected an integer >= 0 (epochs)")
    if wait and not checked:
        raise ValueError("bc.turn_wait needs the BC turn check, i.e. a predator-prey expert with "
                         "one predator; set bc.turn_wait: 0")
    return int(wait)


def attack_frames(bc_cfg, role: str, ds) -> AttackFrames | None:
    """The :class:`AttackFrames` of ``bc.attack_share`` (one number or per role),
    ``bc.attack_radius`` and ``bc.attack_warmup`` / ``bc.attack_warmup_share`` (one value or per
    role) for ``role``, None when ``bc.attack_share`` is unset (a warning then says that a set
    ``bc.attack_warmup`` is ignored); errors name the field."""
    share = per_role(bc_cfg.get("attack_share"), role, None)
    warm = per_role(bc_cfg.get("attack_warmup"), role, None)
    warm = 0 if warm is None else warm
    if isinstance(warm, bool) or not isinstance(warm, int) or warm < 0:
        raise ValueError(f"bc.attack_warmup = {warm!r} for {role}: expected an integer >= 0 (epochs) or null")
    if share is None:
        if warm:  # e.g. bc.attack_share=null on the predator-prey default: nothing to warm up
            log.warning("BC %s: bc.attack_warmup=%d is ignored, as bc.attack_share is null (the "
                        "warmup raises the attack frames' share of the loss)", role, warm)
        return None
    radius = float(bc_cfg.get("attack_radius", 8.0))
    if not 0.0 <= float(share) <= 1.0:
        raise ValueError(f"bc.attack_share = {share!r} for {role}: expected a number in [0, 1]")
    warm_share = float(per_role(bc_cfg.get("attack_warmup_share", 0.9), role, 0.9))
    if warm and not float(share) <= warm_share <= 1.0:
        raise ValueError(f"bc.attack_warmup_share = {warm_share!r} for {role}: expected a number in "
                         f"[bc.attack_share, 1] = [{float(share)}, 1], or set bc.attack_warmup: null")
    if not radius > 0:
        raise ValueError(f"bc.attack_radius = {radius!r}: expected a number > 0 (arena units)")
    if int(ds.n_predators) != 1:
        raise ValueError(f"bc.attack_share needs a predator-prey expert with one predator "
                         f"(this one has {int(ds.n_predators)}); set bc.attack_share: null")
    return AttackFrames(float(share), radius, float(ds.scaling["dist_scale"]), role, int(warm), warm_share)


def train_bc(cfg, ds, device: torch.device | str | None = None, tracker=None,
             progress: bool = True, fingerprint: dict | None = None) -> BCPolicies:
    """BC-pretrain one policy per role of ``ds`` (config groups ``policy`` and ``bc``) and
    save them to ``cfg.paths.bc`` (:func:`ppgail.models.checkpoint.save_modules`;
    ``fingerprint``, by default the one of ``cfg``, is stored with them).

    Every draw comes from the named streams ``bc/<role>`` (batch order) and
    ``bc/<role>/init`` (initial weights) of ``cfg.seed``; the global RNG is neither read
    nor reseeded."""
    from ppgail.analysis.flee import epoch_share, row_learned
    from ppgail.config import to_container
    from ppgail.models.checkpoint import dataset_meta, save_modules

    device = torch.device(device) if device is not None else ds.device
    out = BCPolicies()
    out.results = {}
    out.noise = noise = {}
    for role, t in ds.roles.items():
        gen = named_generator(int(cfg.seed), f"bc/{role}", "cpu")
        n_in = int(t.x.shape[-1]) - 1
        policy = build_module(
            lambda n_in=n_in, role=role: ModularPolicy.from_cfg(cfg.policy, n_in, role),
            named_generator(int(cfg.seed), f"bc/{role}/init", "cpu"))
        policy = policy.to(device)
        metrics = epoch_share(ds, role, *_turn_settings(cfg))
        res = fit_bc(policy, t.x, t.mask, t.agent_mask, ds.split["train"], ds.split.get("val"),
                     lr=float(cfg.bc.lr), batch_size=int(cfg.bc.batch_size),
                     max_epochs=role_epochs(cfg.bc.max_epochs, role), patience=int(cfg.bc.patience),
                     role=role, tracker=tracker, generator=gen, progress=progress,
                     attack=attack_frames(cfg.bc, role, ds), loss=str(cfg.bc.get("loss", "mse")),
                     epoch_metrics=metrics, wait=turn_wait(cfg.bc, role, metrics is not None),
                     wait_for=row_learned, tobit_scale=tobit_scale(cfg, role))
        out[role] = policy
        out.results[role] = res
        if bool(cfg.bc.get("fit_noise", False)):  # the noise row only (ppgail.train.bc_noise)
            nf = fit_noise(policy, t.x, t.mask, t.agent_mask, ds.split["train"], ds.split.get("val"),
                           int(cfg.bc.get("noise_frames", 20000)),
                           named_generator(int(cfg.seed), f"bc/{role}/noise", "cpu"))
            noise[role] = vars(nf)
            if tracker is not None:
                tracker.log_metrics({f"bc/{role}/noise_{k}": float(v) for k, v in vars(nf).items()},
                                    step=max(res.epochs - 1, 0))
    out.turns = turns = turn_check(cfg, out, ds)  # MLflow has it per epoch (bc/<role>/val_turn_share)
    summary = {r: {k: v for k, v in vars(res).items() if k != "history"}
               for r, res in out.results.items()}
    for r, c in turns.items():
        summary[r]["turn_share"] = c
    for r, nf in noise.items():
        summary[r]["noise"] = nf
    extra = {"bc": summary}
    if fingerprint is None:  # the job's own config built it (ppgail.data.fingerprint)
        from ppgail.data.fingerprint import expected

        fingerprint = expected(cfg, "bc").to_dict()
    extra["fingerprint"] = fingerprint
    save_modules(cfg.paths.bc, dict(out), to_container(cfg), dataset_meta(ds), extra=extra)
    return out


def tobit_scale(cfg, role: str) -> float | None:
    """The fixed noise of ``bc.loss=tobit`` for ``role``: its ``train.start_scale`` (None when
    unset, or when ``bc.loss`` is not ``tobit``)."""
    from omegaconf import OmegaConf

    if str(OmegaConf.select(cfg, "bc.loss", default="mse")) != "tobit":
        return None
    v = per_role(OmegaConf.select(cfg, "train.start_scale", default=None), role, None)
    return None if v is None else float(v)


def _turn_settings(cfg) -> tuple[float, int, int]:
    """(radius, windows, seed) of the BC turn check: ``train.long_eval.turn_radius`` (the in-run
    judge's), ``evaluate.flee_windows`` validation windows, ``seed``."""
    from omegaconf import OmegaConf

    return (float(OmegaConf.select(cfg, "train.long_eval.turn_radius", default=8.0)),
            int(OmegaConf.select(cfg, "evaluate.flee_windows", default=256)), int(cfg.seed))


def turn_check(cfg, policies: dict, ds) -> dict[str, dict]:
    """:func:`ppgail.analysis.flee.flee_check` of BC ``policies`` at the in-run judge's radius
    (``train.long_eval.turn_radius``) on ``evaluate.flee_windows`` validation windows, with a
    warning per role that turns nearer chance than the expert (``{}`` without one predator)."""
    from ppgail.analysis.flee import flee_check, flee_warnings

    check = flee_check(policies, ds, *_turn_settings(cfg))
    for line in flee_warnings(check):
        log.warning(line)
    return check


def load_bc(path, ds=None, device: torch.device | str | None = None) -> dict[str, ModularPolicy]:
    """The BC policies saved by :func:`train_bc`; with ``ds`` the feature layout of every
    role must match (:class:`ppgail.models.checkpoint.CheckpointError` otherwise)."""
    from ppgail.models.checkpoint import feature_layout, load_modules

    expect = {"layout": feature_layout(ds)} if ds is not None else None
    with torch.random.fork_rng(devices=[]):  # rebuilding runs the default init: keep the
        return load_modules(path, expect, device, kind=ModularPolicy)  # global RNG as is
