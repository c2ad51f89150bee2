# @package _global_
# Half of every critic batch and of the rollout start states are attack windows.
lever_name: stratified
trainer:
  stratify: {attack_share: 0.5}
