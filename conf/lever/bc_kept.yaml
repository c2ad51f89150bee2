# @package _global_
# Start from BC and keep a BC loss during training (ES: fitness - w x BC MSE; ppo/bptt: loss + w x BC MSE).
lever_name: bc_kept
defaults:
  - override /stabiliser: [ema, es_clip, disc_noise, param_decay, bc_pretrain]
train:
  bc_weight: 10.0
trainer:
  bc_weight: 1.0
