# @package _global_
# Stabiliser ablation (thesis §4.5): without lr / sigma decay.
# Run them all with `python train.py -m 'ablation=glob(*)'` (`make ablation`).
defaults:
  - override /stabiliser: [ema, es_clip, disc_noise]
  - override /lever: none        # the thesis' ES (Algorithm 1) with these stabilisers, whatever the expert's default
  - override /trainer: es
sweep: ablation
run_name: ablation-no_param_decay-s${seed}
