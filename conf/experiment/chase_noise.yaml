# @package _global_
# The best chase measured so far as one command (docs/results.md, session 21), an option and not
# the predator-prey default, because it missed on one fresh seed of two under its rule:
#   python train.py experiment=chase_noise seed=<s>
# On the predator-prey default (BC with bc=per_role, then PPO for both roles with lever=chase):
# polar neighbour rows; both of BC's untrained noises set before GAIL (the predator's at 0.5 for
# the chase, session 19; the prey's at 1.0 for the school's order, session 21); PPO held near that
# start by a KL anchor (which also keeps PPO from narrowing the prey's noise); 600 s of GAIL.
# Held out on seeds 9-12: the last policies had pursuit and escape within 0.05 of the expert on
# 9, 10 and 11, both feature Sinkhorns in band on 9 and 11 (seed 10's prey 0.02 outside); on
# seed 12 BC's school was too loose at any prey noise, and GAIL kept that miss.
# Session 22: with train.select_on=long/chase train.long_eval.every=5 (an option, not set here:
# its rule failed on fresh seed 14, where every source missed the prey Sinkhorn) best.pt met the
# chase on five fresh seeds of six, the last policies on five, BC with the set noise on four.
# Session 23, paired against BC with the set noise at 96 held-out starts: over seven seeds GAIL's
# 600 s changed no chase metric on average; alone on the 2-core VM this command took 29.6 min.
# Session 24: bc=per_role now warms the prey up on the attack frames (bc.attack_warmup={prey: 20});
# BC with the set noise then met the chase and both Sinkhorns on three held-out seeds of four (old BC: one).
# Session 27: the lone predator's PPO took 4 Adam steps per iteration (2048 transitions, one minibatch);
# with 8 minibatches of 256 (32 steps) GAIL from that BC met the goal on seeds 22-25 (the start:
# three) with no paired metric further; on fresh seed 26 it changed nothing (docs/results.md).
# Session 28, with the goal's band for contact and distance on held-out starts: the last policies
# met the whole goal on seeds 22-28 five times of seven (the BC start: twice), fresh 27 and 28 included.
# Session 29 (snapshot_every: the evaluate stage's held-out "sustained"): on fresh seeds 29-31 the goal
# held at every snapshot of the last 20 % on 29 and 30, at none on 31 (contact), as for the BC start.
defaults:
  - override /expert: couzin_predator_prey
policy:
  inputs: polar
train:
  start_scale: {predator: 0.5, prey: 1.0}
  time_budget_s: 600
  snapshot_every: 2          # the evaluate stage's held-out "sustained over the last 20 %"
trainer:
  anchor_kl: {predator: 1.0, prey: 1.0}
  minibatch: {predator: 256, prey: 2048}
