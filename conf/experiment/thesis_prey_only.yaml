# @package _global_
# Appendix C, table 3: the Couzin prey-only model (thesis §5.1).
# `python train.py experiment=thesis_prey_only` (hours on a GPU: 3000 generations x 64 perturbations).
defaults:
  - override /expert: couzin_prey
  - override /env: couzin
  - override /reward: mean                  # prey_update_mode: mean
  - override /discriminator: per_role
  - override /stabiliser: [ema, es_clip, disc_noise, param_decay]   # pretrain: False
  - override /lever: none                   # the thesis has no lever (the expert's default is lever=prey)
  - override /trainer: es                   # Algorithm 1 (the expert's default is ppo)

expert:
  max_steps: 500                            # max_steps
train:
  encoder_epochs: null                      # first-use VICReg with the full encoder.epochs
  num_generations: 3000                     # num_generations
  gamma: 0.999                              # gamma
  performance_eval: 5                       # performance_eval
  pert_steps: 100                           # pert_steps
  init_steps: 500                           # init_steps
es:
  num_perturbations: 64                     # num_perturbations
  prey: {lr: 5.0e-4, sigma: 0.1}            # lr_policy, sigma
critic:
  prey: {lr: 5.0e-4, lambda_gp: 5.0, noise: 0.005, balance: 2}   # lr_disc, lambda_gp, noise, dis_balance_factor
env:                                        # environment settings
  width: 50.0
  height: 50.0
  prey_speed: 5.0
  pred_speed: 5.0
  step_size: 0.5
  max_turn: 0.25
run_name: thesis_prey_only
