# Identity stage (python -m ppgail.stages.identify; ppgail.video.identity): fragments -> exactly
# n_prey identities with a per-video appearance CNN + motion continuity. See docs/identity.md.
enabled: true                 # the track stage runs it inline (video.tracks = identified tracks)
input: ${paths.video}/tracks_raw.parquet   # the track stage's cleaned tracks before identities
report: ${video.reports}/identity.json     # + identity.md beside it
n_prey: ${oc.select:video.n_prey,null}     # the known number of prey; null = the modal count
split_distance: 1.0           # cut fragments where two prey are closer than this many body lengths
crop_px: 20                   # crop side in px (the CNN's input)
crop_bl: 1.2                  # body lengths the crop covers (1.6 until session 33)
crops_per_fragment: 16        # crops classified per fragment
train_crops_per_fragment: 60  # crops per member of a global fragment (training)
min_crops_per_identity: 20    # fewer in the best global fragment -> motion-only assignment
holdout: 0.2                  # last part (in time) of each training fragment held out
min_accuracy: 0.5             # held-out accuracy below this -> motion-only (the model cannot tell them apart)
epochs: 60                    # 20 until session 33: the CNN underfit (held-out accuracy 0.27-0.36 on 300-frame tuning looks)
batch: 128
lr: 0.01
width: 16                     # channels of the first conv block
threads: 1                    # torch threads while training (a tiny CNN: more threads only wait on each other)
accumulate: 8                 # further global fragments tried for more training crops
accumulate_certainty: 0.8     # each member's mean class probability needed to accept one
evidence_crops: 4             # appearance evidence of a fragment counts as at most this many crops (8 until session 33: overconfident)
appearance_weight: 1.0
motion_sigma_bl: 0.5          # motion cost: Gaussian spread (body lengths) at a gap of 0 frames
motion_sigma_growth: 0.3      # ... growing by this many body lengths per frame of gap
max_extrapolation: 10         # frames of constant-velocity extrapolation over a gap
new_identity_cost: 12.0       # cost of starting an identity not yet seen
group_window: 3               # fragments starting within this many frames are matched together
same_track_bonus: 2.0        # nats: a fragment continuing the same raw track right after (the tracker linked them)
min_confidence: 0.6           # assignments below this posterior are listed (and drawn grey "?")
edge_frames: 30               # identities starting/ending further than this from the ends are flagged
max_listed: 200               # entries per list in the report
fill_gap: 15                  # interpolate gaps of up to this many frames inside an identity (occlusions, crossings); 0 = off
predator_reach_bl: 3.0        # a prey that vanishes and reappears within this many body lengths of the predator's centre was hidden by it: matched and filled along the predator's track (0 = off; session 34)
predator_gap: 300             # ... for hidden spells of up to this many frames
