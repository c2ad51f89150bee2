# Couzin et al. (2002) classic collective states in 2-D (benchmarks/bench_couzin_states.py):
# N = 100, r_r = 1, Δr_a = 14, blind angle 90 deg, noise 0.05 rad, start in a square of side
# 2 sqrt(N) with random headings. Radii are the zones' OUTER radii: r_orientation = r_r + Δr_o,
# r_attraction = r_orientation + Δr_a. Δr_o = 0 swarm, 2 torus, 20 highly parallel, e.g.
#   expert=couzin_2002 expert.couzin.r_orientation=21 expert.couzin.r_attraction=35
defaults:
  - override /env@_global_.env: couzin_2002
name: couzin_2002
source: couzin
n_prey: 100
n_predators: 0
episodes: 10
max_steps: 3000
warmup_steps: 0
couzin:
  r_repulsion: 1.0
  r_orientation: 3.0            # Δr_o = 2: torus
  r_attraction: 17.0            # Δr_a = 14
  blind_angle_deg: 90.0
  noise_std: 0.05
  turn_rate: ${env.max_turn}
  boundary: ${env.boundary}
  init: square
  init_side: 20.0               # 2 sqrt(N)
predator: null
