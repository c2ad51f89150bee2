# @package _global_
# A tiny, clearly learnable imitation problem: does GAIL-ES learn at all? (issue "Measure what
# the policies learned, honestly", item 6; tests/test_learning.py runs it in ~15 s.)
#   python train.py experiment=sanity_straight
# The expert: 6 Couzin prey that can barely turn (turn_rate 0.02 rad/step, noise 0.01) in an
# arena without walls, so every expert transition is "swim straight" (mean |turn| ~0.013 rad).
# Freshly initialised policies turn 3x as much and with a bias of 1-4 expert standard deviations,
# which the encoder-free distance on (speed, turn) (evaluate.feature_k=0) sees at once.
# The critic reads the relational features (critic.input=features): the 2-epoch tiny encoder
# collapses (VICReg std ~0), and a critic on a collapsed embedding has no gap to give.
# es_clip is the one stabiliser: without it, 2 of 6 tuning seeds drift away after ~100
# generations (docs/results.md, "Sanity: learning to swim straight").
defaults:
  - override /stabiliser: [es_clip]
  - override /lever: none          # ES from random policies (couzin_prey's default is lever=prey, PPO from BC)
  - override /trainer: es
env:
  boundary: none
expert:
  n_prey: 6
  episodes: 8
  max_steps: 60
  couzin:
    noise_std: 0.01
    turn_rate: 0.02
threads: 1
train:
  num_generations: 100
  performance_eval: 10
  checkpoint_every: 50
  init_steps: 20
  init_episodes: 16
  pert_steps: 15
  episodes: 2
  eval_batch: 32
  baseline_mc: 5
  final_batches: 4
windows:
  length: 4
  stride: 1
es:
  num_perturbations: 8
  prey: {lr: 0.1, sigma: 0.1}
encoder:
  epochs: 2
  embed_dim: 8
  z_dim: 4
  hidden: 16
  projector: [16, 16]
bc:
  max_epochs: 3
policy:
  hidden: [16, 8, 4]
critic:
  input: features
  hidden: [32, 16, 8]
  batch_size: 32
  prey: {lr: 3.0e-3, balance: 4}
evaluate:
  feature_k: 0
