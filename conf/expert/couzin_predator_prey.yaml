# Couzin predator-prey expert, thesis §5.2 / table 4: agent 0 the predator, 32 prey.
# `python -m ppgail.stages.simulate expert=couzin_predator_prey` writes paths.tracks.
# Prey: the zonal rules of couzin_prey, but a prey closer than threat_radius to the predator
# turns straight away from it (priority over the social rules). Predator: heads for the nearest
# prey within chase_radius in its field of view, else for the prey's centre of mass, at
# env.pred_speed with its own turn rate (same speed as the prey, as in the thesis: it follows a
# fleeing prey at a roughly constant distance).
defaults:
  - override /env@_global_.env: couzin
  # The chase default (docs/results.md "The chase, BC trained to convergence"): BC with the
  # predator trained to convergence, then ES-GAIL started from it with the BC loss kept.
  # `lever=none` gives ES from random policies (the thesis' setting, random-level chase).
  - override /lever@_global_.lever: bc_kept
  - override /bc@_global_.bc: per_role
  # PPO for the predator, ES for the prey (docs/results.md "The predator's drift is a random
  # walk"): ES moves the predator like its null control and closes in on the prey; PPO keeps
  # contact at the expert's level. `trainer=es` gives ES for both roles (the thesis).
  - override /trainer@_global_.trainer: ppo_predator
name: couzin_predator_prey
source: couzin
n_prey: 32
n_predators: 1
episodes: 16
max_steps: 500            # table 4; each recording has max_steps + 1 frames
warmup_steps: 0
couzin:
  r_repulsion: 2.0
  r_orientation: 20.0
  r_attraction: 30.0
  blind_angle_deg: 90.0
  noise_std: 0.05
  turn_rate: ${env.max_turn}
  boundary: ${env.boundary}
  init: square
  init_side: 20.0
predator:
  threat_radius: 8.0      # prey inside it turn away from the predator (all-round detection)
  chase_radius: 15.0      # nearest perceived prey inside it is chased, else the group centre
  fov_deg: 270.0
  turn_rate: ${env.max_turn}
  noise_std: 0.05
  init_distance: 20.0     # predator starts this far from the arena centre, heading to it
