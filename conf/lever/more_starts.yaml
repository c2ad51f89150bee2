# @package _global_
# Eight expert start states per ES member instead of two (ppo/bptt: twice the worlds).
lever_name: more_starts
train:
  episodes: 8
