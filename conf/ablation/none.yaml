# @package _global_
# Stabiliser ablation (thesis §4.5): no stabiliser at all.
# Run them all with `python train.py -m 'ablation=glob(*)'` (`make ablation`).
defaults:
  - override /stabiliser: []
  - override /lever: none        # the thesis' ES (Algorithm 1) with these stabilisers, whatever the expert's default
  - override /trainer: es
sweep: ablation
run_name: ablation-none-s${seed}
