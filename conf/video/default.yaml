# From video to tracks (thesis §3.1-3.2): demo rendering, detection, tracking, cleaning and
# tracking quality. Stages: render, detect, track, track_eval, overlay, detector_train.
input: ${paths.video}/demo.mp4          # a video, a folder of videos or a glob; one recording per file
detections: ${paths.video}/detections.parquet
tracks: ${paths.data}/tracks/video.parquet   # = paths.tracks of expert=video
ground_truth: ${paths.video}/demo_gt.parquet # for track_eval (the renderer writes it)
reports: ${paths.video}/reports
corrections: null                       # CSV: action,recording,track_id,into_id,start_frame,end_frame
attacks: ${paths.video}/attacks.csv     # attack intervals from the corrections (recording,start_frame,end_frame)

demo:                                   # python -m ppgail.stages.render
  recording: demo
  expert: couzin_predator_prey          # Couzin expert simulated for the demo (its own config file)
  n_prey: null                          # null = the expert's (32)
  seed: ${seed}
  frames: 900
  prey_speed_bl: 0.3                    # body lengths per frame (thesis: ~10 px/frame, ~32 px prey)
  warmup_steps: 0                       # simulation steps before frame 0
labels:                                 # YOLO-format labels for detector_train
  dir: ${paths.video}/labels
  n_frames: 100                         # thesis: 100 annotated frames
  val_fraction: 0.2
  seed_offset: 1                        # labels come from another simulated episode (seed + offset)
  styles: null                          # list of style seeds: n_frames shared out over one episode per
                                        # randomised look (e.g. [1000, 1001, ...]; never held-out seeds)
  appearance: null                      # their appearance mode; null = video.render.appearance
render:                                 # ppgail.video.render.Style; sizes are fractions of the width
  width: 1080                           # 2160 like the thesis' cut recordings
  height: 1080
  fps: 30.0
  margin: 0.04
  prey_length: 0.015                    # 16 px at 1080 (thesis: ~30 px in 2048^2 frames)
  prey_aspect: 0.24
  predator_length: 0.075
  predator_aspect: 0.14
  shadow: true
  motion_blur: true
  glare: true
  wall_clearance: 0.5                   # fish centres stay >= this many prey lengths inside the walls
  noise_std: 2.5
  style: null                           # a style seed: draw the whole look from it (floor, polarity,
                                        # contrast, colour, shadows, glare, blur, noise, JPEG, sizes,
                                        # bending, vignetting; ppgail.video.render_style); null = this look
  appearance: identical                 # identical prey, or individual (size, shade, marking per prey)

clean:                                  # ppgail.video.clean.clean_tracks
  max_speed: auto                       # px/frame; auto = speed_factor x the speed_quantile of all steps
  speed_quantile: 0.99
  speed_factor: 1.5
  split_speed: null                     # px/frame; null = 3 x max_speed
  link_gap: 10                          # join fragments up to this many frames apart (0 = off)
  link_dist: auto                       # px at the extrapolated position; auto = link_dist_bl prey lengths
  link_dist_bl: 0.6                     # (the median prey length of the detections)
  max_gap: 5                            # interpolate gaps up to this many frames
  min_length: 10                        # drop prey tracks shorter than this (frames)

overlay:                                # python -m ppgail.stages.overlay
  recording: null                       # null = the first
  start: 0
  stop: 300
  trail: 15
  scale: 1.0
  out: ${paths.video}/overlay.mp4

eval:                                   # python -m ppgail.stages.track_eval
  threshold_bl: 1.0                     # centroid matching distance in prey body lengths
  body_length_px: null                  # null = from the ground truth's render metadata
