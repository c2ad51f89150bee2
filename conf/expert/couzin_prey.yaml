# Couzin (2002) prey-only expert, thesis §5.1 / table 3.
defaults:
  - override /env@_global_.env: couzin
name: couzin_prey
source: couzin
n_prey: 32
n_predators: 0
episodes: 16              # simulated recordings
max_steps: 500            # table 3
couzin:
  r_repulsion: 1.0
  r_orientation: 4.0      # outer radius of the orientation zone
  r_attraction: 15.0      # outer radius of the attraction zone
  blind_angle_deg: 90.0
  noise_std: 0.05         # rad per step
  turn_rate: ${env.max_turn}   # rad per step
  boundary: ${env.boundary}
  init: square            # square of side init_side around the arena centre
  init_side: 20.0
predator: null
