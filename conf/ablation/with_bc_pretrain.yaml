# @package _global_
# Stabiliser ablation (thesis §4.5): the reference plus BC pretraining.
# Run them all with `python train.py -m 'ablation=glob(*)'` (`make ablation`).
defaults:
  - override /stabiliser: [bc_pretrain, ema, es_clip, disc_noise, param_decay]
  - override /lever: none        # the thesis' ES (Algorithm 1) with these stabilisers, whatever the expert's default
  - override /trainer: es
sweep: ablation
run_name: ablation-with_bc_pretrain-s${seed}
