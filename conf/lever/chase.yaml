# @package _global_
# The predator-prey default since session 15 (docs/results.md "PPO prey keep the flee"):
# start from BC and keep its loss (as bc_kept), the prey's PPO epochs on a random 8192 of
# their transitions per iteration, critics on 200-step rollouts from 4 starts, PPO worlds that
# live 192 steps, a predator critic on relational features, the in-run 200-step judge every
# 10 iterations, 1200 s of training. With expert=couzin_predator_prey's trainer=ppo (both roles).
# Polar neighbour rows (policy.inputs=polar, session 18; docs/results.md "Polar neighbour rows")
# are an option, not this default: BC then resolves the repulsion zone and GAIL's last policies
# had both feature Sinkhorns in band on three of five seeds, but on three of five a loud
# untrained predator noise cost the chase, the fresh held-out seed 4 among them.
# ES moves the prey off BC by a random walk (its fitness ranks the members by the BC term, and
# the rank-normalised, clipped step has a fixed size), losing the flee; PPO's gradient step keeps it.
lever_name: chase
defaults:
  - override /stabiliser: [ema, es_clip, disc_noise, param_decay, bc_pretrain]
train:
  bc_weight: 10.0           # ES roles only (trainer=ppo_predator / es)
  init_steps: 200
  init_episodes: 4
  time_budget_s: 1200
  long_eval: {every: 10}
trainer:
  bc_weight: 1.0
  world_steps: 192          # PPO: a multiple of trainer.horizon (32)
  max_transitions: {prey: 8192}
critic:
  input: {predator: features, prey: embedding}
