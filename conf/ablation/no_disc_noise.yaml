# @package _global_
# Stabiliser ablation (thesis §4.5): without critic input noise.
# Run them all with `python train.py -m 'ablation=glob(*)'` (`make ablation`).
defaults:
  - override /stabiliser: [ema, es_clip, param_decay]
  - override /lever: none        # the thesis' ES (Algorithm 1) with these stabilisers, whatever the expert's default
  - override /trainer: es
sweep: ablation
run_name: ablation-no_disc_noise-s${seed}
