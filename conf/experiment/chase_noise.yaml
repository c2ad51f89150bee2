# @package _global_
# Since session 31 the predator-prey default (`python train.py expert=couzin_predator_prey`):
# kept as the name the results of sessions 21-30 use. The settings and their history are in
# conf/lever/chase_noise.yaml.
#   python train.py experiment=chase_noise seed=<s>
defaults:
  - override /expert: couzin_predator_prey
  - override /lever: chase_noise
