# The thesis rule (§3.2.1): every frame of the window has exactly 1 predator and N prey, all
# usable, with the same track ids throughout. A window frame t needs the raw frames t-1, t, t+1.
mode: strict
length: 10
stride: 1
min_present: 1.0          # (masked mode only)
require_predator: true
n_prey: null              # N: null = expert.n_prey (Couzin), else the largest prey group (video: set 32 like the thesis)
split: recording
val_fraction: 0.2
block_frames: null
max_windows: 2000        # cap (evenly spaced, attack windows always kept) bounding memory; null = all
report_max_length: 15
