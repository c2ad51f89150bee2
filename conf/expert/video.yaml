# Tracks from aquarium videos (thesis §3, table 5). Point `tracks` at your own tracks table,
# or run the DVC pipeline (`make repro`) which renders, detects and tracks a demo video.
defaults:
  - override /env@_global_.env: video
name: video
source: video
tracks: ${paths.data}/tracks/video.parquet
n_predators: 1
attacks_csv: null         # optional labelled attack intervals: recording,start_frame,end_frame
attack_weight: 1.0        # oversampling weight of attack windows in the loaders
