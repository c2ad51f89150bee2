# @package _global_
# Appendix C, table 4: the Couzin predator-prey model (thesis §5.2).
defaults:
  - override /expert: couzin_predator_prey
  - override /env: couzin
  - override /reward: mean                  # prey/pred_update_mode: mean (lambda = None)
  - override /discriminator: per_role
  - override /stabiliser: [ema, es_clip, disc_noise, param_decay]   # pretrain: False
  - override /lever: none                   # the thesis has no chase lever (the expert's default is chase)
  - override /bc: default                   # nor per-role BC epochs
  - override /trainer: es                   # Algorithm 1 for both roles (the expert's default is ppo)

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
  prey: {lr: 2.0e-4, sigma: 0.1}            # lr_prey_policy, sigma_prey
  predator: {lr: 1.0e-4, sigma: 0.08}       # lr_pred_policy, sigma_pred
critic:
  prey: {lr: 5.0e-4, lambda_gp: 5.0, noise: 0.005, balance: 2}       # lr_prey_disc, lambda_gp_prey, prey_noise, prey_dis_balance_factor
  predator: {lr: 2.0e-4, lambda_gp: 10.0, noise: 0.005, balance: 2}  # lr_pred_disc, lambda_gp_pred, pred_noise, pred_dis_balance_factor
env:
  width: 50.0
  height: 50.0
  prey_speed: 5.0
  pred_speed: 5.0
  step_size: 0.5
  max_turn: 0.25
run_name: thesis_couzin_predator_prey
