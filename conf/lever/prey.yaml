# @package _global_
# The prey-only default since session 30 (expert=couzin_prey; docs/results.md "The prey-only default
# from BC"): lever=chase's BC start and kept BC loss, critics on 200-step rollouts and PPO worlds that
# live 192 steps, here with trainer=ppo (the expert's default), polar neighbour rows, BC's untrained
# noise set to 1.0 before GAIL, PPO held near that start by a KL anchor, and 30 BC epochs + at most
# 210 s of GAIL, cut by train.deadline_s, so that the chain from nothing fits 15 min on 2 cores.
# `lever=none trainer=es` is the ES default of sessions 1-29 (ES from random policies: outside the
# band on held-out starts).
lever_name: prey
defaults:
  - chase
  - _self_
policy:
  inputs: polar
bc:
  max_epochs: 30
train:
  start_scale: {prey: 1.0}
  time_budget_s: 210
  deadline_s: 720            # ... or less: the loop stops 12 min after the command started (BC included), so
                             # that with the verdicts after it (~110 s on a slow VM) the chain stays inside 15 min
  snapshot_every: 2         # the evaluate stage's held-out "sustained over the last 20 %"
trainer:
  anchor_kl: {prey: 1.0}
