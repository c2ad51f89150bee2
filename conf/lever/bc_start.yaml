# @package _global_
# Start every trainer from the BC policies (the thesis' bc_pretrain stabiliser).
lever_name: bc_start
defaults:
  - override /stabiliser: [ema, es_clip, disc_noise, param_decay, bc_pretrain]
