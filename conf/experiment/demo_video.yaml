# @package _global_
# The DVC demo (`make repro`, dvc.yaml): the rendered demo video (1080 x 1080 px) through the whole
# chain render -> detect -> track -> tensors -> encoder -> bc -> gail -> evaluate, sized to finish in
# minutes on 2 CPU cores. Every stage of dvc.yaml uses this one file, so they agree on the arena.
defaults:
  - override /expert: video
  - override /env: video
  - override /stabiliser: [bc_pretrain, ema, es_clip, disc_noise, param_decay]   # table 5: pretrain

paths:                    # explicit artefact paths: the outs of dvc.yaml (checked by fingerprint)
  tensors: ${paths.data}/tensors/video.pt
  encoder: ${paths.data}/encoder/video.pt
  bc: ${paths.data}/bc/video.pt
env:                      # the demo video's frame; speeds as the renderer moves the fish (px/frame)
  width: 1080.0
  height: 1080.0
video:
  demo:
    frames: 450
windows:
  n_prey: null            # masked windows: any group size the tracker finds
encoder:
  epochs: 15
bc:
  max_epochs: 60
train:
  encoder_epochs: null    # GAIL uses the encoder stage's encoder (encoder.epochs)
  num_generations: 30
  performance_eval: 5
  checkpoint_every: 10
  init_steps: 60
  pert_steps: 20
es:
  num_perturbations: 16
run_name: demo_video
