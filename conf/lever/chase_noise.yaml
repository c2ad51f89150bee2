# @package _global_
# The predator-prey default since session 31 (expert=couzin_predator_prey; docs/results.md "The chase
# default from the set noise"), the best chase measured, which was experiment=chase_noise (sessions
# 21-29). On lever=chase (BC start with its loss kept, critics on 200-step rollouts, PPO worlds that
# live 192 steps, a relational predator critic):
# - polar neighbour rows (session 18), so that BC resolves the zone of repulsion;
# - both of BC's untrained noises set before GAIL: the predator's at 0.5 for the chase (session 19),
#   the prey's at 1.0 for the school's order (session 21);
# - PPO held near that start by a KL anchor (which also keeps PPO from narrowing the prey's noise);
# - 8 minibatches of 256 for the lone predator's 2048 transitions (session 27);
# - 600 s of GAIL and snapshots every 2 iterations (the evaluate stage's "sustained", session 29).
# History (docs/results.md, "The chase"): session 21 set both noises and the anchor; session 22's chase
# score for best.pt was not adopted; session 23 paired GAIL against its start (`bc_start`) at 96
# held-out starts: no chase metric changed on average; session 24's BC warmup on the attack frames
# made the start meet the chase on three held-out seeds of four; session 27 split the predator's
# minibatch; sessions 28-29 measured the goal's own bands and "sustained over the last 20 %".
# Held out (96 starts x 200 steps), the last policies met the whole chase goal on seeds 22-36 eleven
# times of fifteen (22-28: five of seven; 29, 30, fresh 32 and 35 at every snapshot of the last 20 %;
# fresh 34 and 36 at last.pt and 4 and 5 of the 7 snapshots;
# not 31, where every source misses the contact band, nor fresh 33, where start and GAIL pursue too
# little), `bc_start` six times; paired against it, GAIL's gains are ties on almost every metric and
# seed, and pooled over seeds 29-36 no chase metric's mean gain excludes zero (session 33).
# Session 31: on held-out seed 29 the default of sessions 15-30 (`lever=chase`) met 2 of the goal's 6
# criteria (pursuit 0.40 and escape 0.34 against the expert's 0.64 and 0.53), this lever 6 of 6.
# `lever=chase` gives that old default (raw rows, BC's noise as fitted, 1200 s).
lever_name: chase_noise
defaults:
  - chase
  - _self_
policy:
  inputs: polar
train:
  start_scale: {predator: 0.5, prey: 1.0}
  time_budget_s: 600
  snapshot_every: 2
trainer:
  anchor_kl: {predator: 1.0, prey: 1.0}
  minibatch: {predator: 256, prey: 2048}
