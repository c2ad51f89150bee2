# @package _global_
# Tiny sizes for tests: seconds, not minutes.
threads: 1
expert:
  n_prey: 6
  episodes: 2
  max_steps: 40
train:
  num_generations: 3
  time_budget_s: null     # lever=chase_noise (the predator-prey default) sets 600 s
  deadline_s: null        # lever=prey (the prey-only default) sets 720 s
  long_eval: {every: 0}   # ... and the in-run 200-step judge, longer than tiny episodes
  performance_eval: 1
  checkpoint_every: 2
  init_steps: 5
  pert_steps: 6
  episodes: 2
  eval_batch: 16
  baseline_mc: 3
  final_batches: 3
windows:
  length: 4
  stride: 1
es:
  num_perturbations: 4
trainer:
  world_steps: null       # lever=chase: 192 (tiny episodes are 40 steps)
encoder:
  epochs: 2
  embed_dim: 8
  z_dim: 4
  hidden: 16
  projector: [16, 16]
bc:
  max_epochs: 3
  turn_wait: 0            # bc=per_role (the predator-prey default) waits up to 30 prey epochs for the flee
policy:
  hidden: [16, 8, 4]
critic:
  hidden: [16, 8, 4]
  batch_size: 8
