# The ppgail pipeline on the rendered demo video: `make repro` (or `dvc repro` in the venv).
# Every stage runs with `experiment=demo_video` (conf/experiment/demo_video.yaml), which sets the
# demo's arena and small sizes; params are read from the conf files directly. Each stage writes
# its outputs atomically (temp file + rename), so an interrupted stage never leaves an output
# that DVC or the next stage takes as complete. To run the chain on your own videos, point
# `video.input` at them (see README "From video to tracks").
stages:
  render:
    cmd: python -m ppgail.stages.render experiment=demo_video
    deps:
      - src/ppgail/stages/render.py
      - src/ppgail/video/render.py
      - src/ppgail/sim
    params:
      - conf/video/default.yaml:
          - demo
          - render
          - labels
      - conf/expert/couzin_predator_prey.yaml:
      - conf/experiment/demo_video.yaml:
    outs:
      - data/video/demo.mp4
      - data/video/demo_gt.parquet
      - data/video/labels
  detect:
    cmd: python -m ppgail.stages.detect experiment=demo_video
    deps:
      - data/video/demo.mp4
      - src/ppgail/stages/detect.py
      - src/ppgail/video
    params:
      - conf/detector/threshold.yaml:
    outs:
      - data/video/detections.parquet
  track:
    cmd: python -m ppgail.stages.track experiment=demo_video
    deps:
      - data/video/detections.parquet
      - src/ppgail/stages/track.py
      - src/ppgail/video/track.py
    params:
      - conf/mot/deepsort.yaml:
      - conf/video/default.yaml:
          - clean
    outs:
      - data/tracks/video.parquet
  track_eval:
    cmd: python -m ppgail.stages.track_eval experiment=demo_video
    deps:
      - data/tracks/video.parquet
      - data/video/demo_gt.parquet
      - src/ppgail/stages/track_eval.py
    params:
      - conf/video/default.yaml:
          - eval
    metrics:
      - data/video/reports/track_eval.json:
          cache: false
  tensors:
    cmd: python -m ppgail.stages.tensors experiment=demo_video
    deps:
      - data/tracks/video.parquet
      - src/ppgail/stages/tensors.py
      - src/ppgail/data
    params:
      - conf/windows/masked.yaml:
      - conf/env/video.yaml:
    outs:
      - data/tensors/video.pt
      - data/reports/video
  encoder:
    cmd: python -m ppgail.stages.encoder experiment=demo_video
    deps:
      - data/tensors/video.pt
      - src/ppgail/stages/encoder.py
      - src/ppgail/models/encoder.py
      - src/ppgail/train/vicreg.py
    params:
      - conf/encoder/default.yaml:
    outs:
      - data/encoder/video.pt
  bc:
    cmd: python -m ppgail.stages.bc experiment=demo_video
    deps:
      - data/tensors/video.pt
      - src/ppgail/stages/bc.py
      - src/ppgail/models/policy.py
      - src/ppgail/train/bc.py
    params:
      - conf/policy/default.yaml:
      - conf/bc/default.yaml:
    outs:
      - data/bc/video.pt
  gail:
    cmd: python train.py experiment=demo_video
    deps:
      - data/tensors/video.pt
      - data/encoder/video.pt
      - data/bc/video.pt
      - train.py
      - src/ppgail/train
      - src/ppgail/models
    params:
      - conf/train.yaml:
          - train
          - seed
      - conf/es/default.yaml:
      - conf/critic/default.yaml:
      - conf/reward/mean.yaml:
    outs:
      - data/gail/video
  evaluate:
    cmd: python -m ppgail.stages.evaluate experiment=demo_video
    deps:
      - data/gail/video
      - data/tensors/video.pt
      - src/ppgail/stages/evaluate.py
      - src/ppgail/analysis
    params:
      - conf/evaluate/default.yaml:
    outs:
      - data/evaluate/video
