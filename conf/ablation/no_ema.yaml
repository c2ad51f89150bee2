# @package _global_
# Stabiliser ablation (thesis §4.5): without EMA policies (the online policies collect the rollouts).
# Run them all with `python train.py -m 'ablation=glob(*)'` (`make ablation`).
defaults:
  - override /stabiliser: [es_clip, disc_noise, param_decay]
sweep: ablation
run_name: ablation-no_ema-s${seed}
