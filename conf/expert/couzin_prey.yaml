# Couzin (2002) prey-only expert, thesis §5.1 / table 3 (arena, speeds, step and turn: env=couzin).
# `python -m ppgail.stages.simulate expert=couzin_prey` writes paths.tracks.
# Zone radii are OUTER radii (r_orientation = r_r + Δr_o, r_attraction = r_orientation + Δr_a),
# sized for this arena: a step moves 5 * 0.5 = 2.5 units, so r_r = 2 keeps neighbours from
# jumping through each other; the wide orientation zone gives a school (polarization ~0.75,
# sparsity ~7 units after ~100 steps) that the 50 x 50 walls keep turning.
defaults:
  - override /env@_global_.env: couzin
  # The prey-only default since session 30 (docs/results.md "The prey-only default from BC"): BC
  # (polar rows, 30 epochs), then PPO from it with a KL anchor, 210 s (lever=prey). `lever=none
  # trainer=es` is ES from random policies, the default until then (outside the band held out).
  - override /lever@_global_.lever: prey
  - override /trainer@_global_.trainer: ppo
name: couzin_prey
source: couzin
n_prey: 32
n_predators: 0
episodes: 16              # simulated recordings
max_steps: 500            # table 3; each recording has max_steps + 1 frames
warmup_steps: 0           # unrecorded steps before frame 0 (0: the schooling transient is recorded)
couzin:
  r_repulsion: 2.0
  r_orientation: 20.0
  r_attraction: 30.0
  blind_angle_deg: 90.0
  noise_std: 0.05         # rad per step (Couzin 2002)
  turn_rate: ${env.max_turn}   # rad per step; must not exceed env.max_turn
  boundary: ${env.boundary}
  init: square            # square of side init_side around the arena centre, random headings
  init_side: 20.0
predator: null
