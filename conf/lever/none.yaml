# @package _global_
# No lever: the configuration as selected (the reference row of the chase ablation).
lever_name: none
