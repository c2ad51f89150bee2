# Windows over contiguous frames; missing individuals are masked (removes the thesis' 1+32 limit).
# A window frame t needs the raw frames t-1, t, t+1 of an agent (velocity and action defined).
mode: masked
length: 10                # T, thesis: 10
stride: 5                 # frames between window starts (1 = every frame; memory grows ~1/stride)
min_present: 0.8          # minimum fraction of the recording's prey slots (its largest group) usable in every frame
require_predator: true    # predator-prey experts: the predator must be usable in every frame
n_prey: null              # strict mode only: exactly this many prey (null: expert.n_prey, else the largest group)
split: recording          # recording | time (a single recording is always split by time blocks)
val_fraction: 0.2
block_frames: null        # time split: block length in frames (null: 5 * (length + 2))
max_windows: 2000        # cap (evenly spaced, attack windows always kept) bounding memory; null = all
report_max_length: 15     # window-count report for T = 1..report_max_length (appendix A table 1)
