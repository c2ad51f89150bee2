# Couzin predator-prey expert, thesis §5.2 / table 4: agent 0 the predator, 32 prey.
# `python -m ppgail.stages.simulate expert=couzin_predator_prey` writes paths.tracks.
# Prey: the zonal rules of couzin_prey, but a prey closer than threat_radius to the predator
# turns straight away from it (priority over the social rules). Predator: heads for the nearest
# prey within chase_radius in its field of view, else for the prey's centre of mass, at
# env.pred_speed with its own turn rate (same speed as the prey, as in the thesis: it follows a
# fleeing prey at a roughly constant distance).
defaults:
  - override /env@_global_.env: couzin
  # The chase default (docs/results.md "The chase default from the set noise", session 31): BC
  # with the predator trained to convergence and the prey's loss weighted towards the frames near
  # the predator (bc: per_role), then PPO-GAIL for both roles from it (lever=chase_noise: polar
  # rows, BC's noise set, a KL anchor, 600 s; it was experiment=chase_noise). `lever=chase` is the
  # default of sessions 15-30, `trainer=ppo_predator` gives ES for the prey (the default until
  # session 14), `trainer=es` ES for both roles (the thesis), `lever=none` ES/PPO from random policies.
  - override /lever@_global_.lever: chase_noise
  - override /bc@_global_.bc: per_role
  - override /trainer@_global_.trainer: ppo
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
