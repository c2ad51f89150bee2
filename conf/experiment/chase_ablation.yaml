# @package _global_
# The chase ablation (issue "Learn the chase"): trainers x signal levers x seeds on Couzin
# predator-prey, each job its own MLflow run with equal wall-clock (train.time_budget_s).
#   python train.py -m experiment=chase_ablation hydra/launcher=joblib_local threads=1   # local
#   python train.py -m experiment=chase_ablation hydra/launcher=slurm device=cuda        # SLURM
# Judge the runs with `python -m ppgail.stages.evaluate run_id=...` (long horizon, held-out
# starts); docs/trainers.md has the table.
defaults:
  - override /expert: couzin_predator_prey
sweep: chase_ablation
run_name: chase-${trainer.label}-${lever_name}-s${seed}
train:
  num_generations: 200
  time_budget_s: 600
hydra:
  sweeper:
    params:
      trainer: es,ppo,bptt,ppo_predator
      lever: none,protect_aug,critic_features,stratified,bc_start,bc_kept,pooled_noise,chase,chase_noise
      seed: 0,1,2
