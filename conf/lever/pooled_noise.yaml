# @package _global_
# One Gaussian turn noise after the attention pooling instead of per-neighbour noise (eq. 6-7).
lever_name: pooled_noise
policy:
  noise: pooled
