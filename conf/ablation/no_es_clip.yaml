# @package _global_
# Stabiliser ablation (thesis §4.5): without relative ES-step clipping.
# Run them all with `python train.py -m 'ablation=glob(*)'` (`make ablation`).
defaults:
  - override /stabiliser: [ema, disc_noise, param_decay]
  - override /lever: none        # the thesis' ES (Algorithm 1) with these stabilisers, whatever the expert's default
  - override /trainer: es
sweep: ablation
run_name: ablation-no_es_clip-s${seed}
