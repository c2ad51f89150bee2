# OpenCV background model + threshold + blob analysis: fast CPU default for clean top-down
# footage (ppgail.video.detectors.threshold). null sizes are calibrated from the video.
kind: threshold
roi: auto                   # auto = the tank floor + compartments found in the background image
                            # (ppgail.video.roi.find_tank; the whole frame when it spans < 25 fish,
                            # reported); null = the whole frame; [x0, y0, x1, y1]
                            # or [[x, y], ...] in pixels; or a mask PNG (python -m ppgail.video.roi)
compartment_classes: [predator]   # classes kept inside a compartment (the predator's corner)
polarity: auto              # fish darker (dark) or lighter (light) than the floor; auto = decided
                            # from the sampled frames (reported in the calibration)
n_background: 40            # frames sampled across the video for the background model
background_percentile: 75   # per-pixel percentile of those frames: fish are dark, so a high one ignores slow fish
threshold: auto             # grey levels from the background; auto = threshold_fraction x the
                            # typical blob peak (fish), kept above the shadows' peaks when the
                            # blob peaks form a fish and a shadow group
threshold_fraction: 0.5
prey_area: null             # px; null = median blob area of the sampled frames
prey_length: null           # px; null = calibrated
predator_area: null         # px; null = calibrated (a blob >= predator_min_ratio prey areas)
predator_min_ratio: 4.0
predator_min_elongation: 2.0   # the predator's body (after the opening) is this elongated (length / width)
predator_kernel: 1.3        # opening disc that separates the predator, in prey widths
head_fraction: 0.3          # front fraction of the predator's body that is its head box
chased_min_area: 0.6        # a piece cut off beyond the head end this many prey areas big is a prey
predator_min_speed: 0.5     # px/frame; slower, the head is the darker end
min_area_frac: 0.3          # blobs below this fraction of a prey area are noise
min_elongation: 1.3         # single-fish blobs must be this elongated (length / width)
merge_fragments: true       # join two small pieces of one fish (a body cut by a lighter marking, the halves
                            # of a large individual), and grow faint fish from specks (pieces.grow_faint)
piece_min_frac: 0.1         # specks of at least this fraction of a prey area are kept as candidate pieces
faint_fraction: 0.5         # hysteresis level for specks, x threshold (and >= 1.5 x the shadows' level)
split: true                 # split touching fish (weighted Gaussian mixture)
split_ratio: 1.5            # a blob of >= this many prey areas holds round(area ratio) fish
split_length: 1.6           # ... or one longer than this many prey lengths
prior_ratio: 1.2            # blobs >= this many prey areas keep the previous frame's fish count
max_split: 8
split_shape_prior: 1.0      # MAP split: each fish a prey-shaped Gaussian (0 = plain EM)
