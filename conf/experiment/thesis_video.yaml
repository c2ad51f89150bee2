# @package _global_
# Appendix C, table 5: the video predator-prey model (thesis §5.3), BC-pretrained.
defaults:
  - override /expert: video
  - override /env: video
  - override /reward: mean                  # prey/pred_update_mode: mean (lambda = None)
  - override /discriminator: per_role
  - override /stabiliser: [bc_pretrain, ema, es_clip, disc_noise, param_decay]   # pretrain: True

train:
  encoder_epochs: null                      # first-use VICReg with the full encoder.epochs
  num_generations: 4000                     # num_generations
  gamma: 0.999                              # gamma
  performance_eval: 5                       # performance_eval
  pert_steps: 100                           # pert_steps
  init_steps: 500                           # not in table 5: as tables 3-4
es:
  num_perturbations: 64                     # num_perturbations
  prey: {lr: 2.0e-4, sigma: 0.1}            # lr_prey_policy, sigma_prey
  predator: {lr: 1.0e-4, sigma: 0.08}       # lr_pred_policy, sigma_pred
critic:
  prey: {lr: 5.0e-4, lambda_gp: 5.0, noise: 0.005, balance: 2}       # lr_prey_disc, lambda_gp_prey, prey_noise, prey_dis_balance_factor
  predator: {lr: 1.0e-4, lambda_gp: 10.0, noise: 0.005, balance: 2}  # lr_pred_disc, lambda_gp_pred, pred_noise, pred_dis_balance_factor
env:
  width: 2160.0
  height: 2160.0
  prey_speed: 10.0
  pred_speed: 10.0
  step_size: 1.0
  max_turn: 0.314
run_name: thesis_video
