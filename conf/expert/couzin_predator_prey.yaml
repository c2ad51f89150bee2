# Couzin predator-prey expert, thesis §5.2 / table 4: 1 predator, 32 prey.
defaults:
  - override /env@_global_.env: couzin
name: couzin_predator_prey
source: couzin
n_prey: 32
n_predators: 1
episodes: 16
max_steps: 500
couzin:
  r_repulsion: 1.0
  r_orientation: 4.0
  r_attraction: 15.0
  blind_angle_deg: 90.0
  noise_std: 0.05
  turn_rate: ${env.max_turn}
  boundary: ${env.boundary}
  init: square
  init_side: 20.0
predator:
  threat_radius: 8.0      # prey inside it turn away from the predator (priority over social rules)
  chase_radius: 15.0      # nearest prey inside it is chased, else the group centre
  fov_deg: 270.0
  turn_rate: ${env.max_turn}
