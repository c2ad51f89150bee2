# The ppgail pipeline on the rendered demo video: `make repro` (or `dvc repro` in the venv).
# Every stage runs with `experiment=demo_video` (conf/experiment/demo_video.yaml), which sets the
# demo's arena, small sizes and explicit artefact paths (data/tensors/video.pt, ...; a file
# there built from another config is refused with the differing keys named, and DVC removes a
# stage's outputs before rerunning it). Params are read from the conf files directly. Each stage
# writes its outputs atomically (temp file + rename), so an interrupted stage never leaves an
# output that DVC or the next stage takes as complete.
#
# deps: every stage depends on the code it imports (whole packages, and the modules every job
# imports: config, cli, seeding, tracking, conf/train.yaml, ...) and on every config file whose
# values it reads (params, or a whole file as a dep). tests/test_dvc.py checks the imports against these lists and that a
# touched module makes `dvc status` report its stages. To run the chain on your own videos,
# point `video.input` at them (docs/video.md).
stages:
  render:
    cmd: python -m ppgail.stages.render experiment=demo_video
    deps:
      - src/ppgail/config.py
      - src/ppgail/cli.py
      - src/ppgail/seeding.py
      - src/ppgail/tracking.py
      - src/ppgail/env_setup.py
      - src/ppgail/__init__.py
      - src/ppgail/stages/__init__.py
      - conf/train.yaml
      - conf/paths/default.yaml
      - conf/experiment/demo_video.yaml
      - conf/tracker/mlflow.yaml
      - src/ppgail/stages/render.py
      - src/ppgail/video
      - src/ppgail/sim
      - src/ppgail/data
      - conf/expert/couzin_predator_prey.yaml
      - conf/env/couzin.yaml
    params:
      - conf/video/default.yaml:
          - demo
          - render
          - labels
    outs:
      - data/video/demo.mp4
      - data/video/demo_gt.parquet
      - data/video/labels
  detect:
    cmd: python -m ppgail.stages.detect experiment=demo_video
    deps:
      - src/ppgail/config.py
      - src/ppgail/cli.py
      - src/ppgail/seeding.py
      - src/ppgail/tracking.py
      - src/ppgail/env_setup.py
      - src/ppgail/__init__.py
      - src/ppgail/stages/__init__.py
      - conf/train.yaml
      - conf/paths/default.yaml
      - conf/experiment/demo_video.yaml
      - conf/tracker/mlflow.yaml
      - data/video/demo.mp4
      - src/ppgail/stages/detect.py
      - src/ppgail/video
      - src/ppgail/data
    params:
      - conf/detector/threshold.yaml:
      - conf/video/default.yaml:
          - input
          - detections
    outs:
      - data/video/detections.parquet
  track:
    cmd: python -m ppgail.stages.track experiment=demo_video
    deps:
      - src/ppgail/config.py
      - src/ppgail/cli.py
      - src/ppgail/seeding.py
      - src/ppgail/tracking.py
      - src/ppgail/env_setup.py
      - src/ppgail/__init__.py
      - src/ppgail/stages/__init__.py
      - conf/train.yaml
      - conf/paths/default.yaml
      - conf/experiment/demo_video.yaml
      - conf/tracker/mlflow.yaml
      - data/video/detections.parquet
      - data/video/demo.mp4
      - src/ppgail/stages/track.py
      - src/ppgail/stages/identify.py
      - src/ppgail/video
      - src/ppgail/data
      - conf/identity/default.yaml
    params:
      - conf/mot/deepsort.yaml:
      - conf/video/default.yaml:
          - clean
          - corrections
          - tracks
          - attacks
    outs:
      - data/tracks/video.parquet
      - data/video/tracks_raw.parquet
      - data/video/reports/identity.json
      - data/video/reports/identity.md
  track_eval:
    cmd: python -m ppgail.stages.track_eval experiment=demo_video
    deps:
      - src/ppgail/config.py
      - src/ppgail/cli.py
      - src/ppgail/seeding.py
      - src/ppgail/tracking.py
      - src/ppgail/env_setup.py
      - src/ppgail/__init__.py
      - src/ppgail/stages/__init__.py
      - conf/train.yaml
      - conf/paths/default.yaml
      - conf/experiment/demo_video.yaml
      - conf/tracker/mlflow.yaml
      - data/tracks/video.parquet
      - data/video/demo_gt.parquet
      - src/ppgail/stages/track_eval.py
      - src/ppgail/video
      - src/ppgail/data
    params:
      - conf/video/default.yaml:
          - eval
    metrics:
      - data/video/reports/track_eval.json:
          cache: false
  tensors:
    cmd: python -m ppgail.stages.tensors experiment=demo_video
    deps:
      - src/ppgail/config.py
      - src/ppgail/cli.py
      - src/ppgail/seeding.py
      - src/ppgail/tracking.py
      - src/ppgail/env_setup.py
      - src/ppgail/__init__.py
      - src/ppgail/stages/__init__.py
      - conf/train.yaml
      - conf/paths/default.yaml
      - conf/experiment/demo_video.yaml
      - conf/tracker/mlflow.yaml
      - data/tracks/video.parquet
      - src/ppgail/stages/tensors.py
      - src/ppgail/stages/expert_tracks.py
      - src/ppgail/data
      - conf/expert/video.yaml
      - conf/env/video.yaml
    params:
      - conf/windows/masked.yaml:
    outs:
      - data/tensors/video.pt
      - data/reports/video
  encoder:
    cmd: python -m ppgail.stages.encoder experiment=demo_video
    deps:
      - src/ppgail/config.py
      - src/ppgail/cli.py
      - src/ppgail/seeding.py
      - src/ppgail/tracking.py
      - src/ppgail/env_setup.py
      - src/ppgail/__init__.py
      - src/ppgail/stages/__init__.py
      - conf/train.yaml
      - conf/paths/default.yaml
      - conf/experiment/demo_video.yaml
      - conf/tracker/mlflow.yaml
      - data/tensors/video.pt
      - src/ppgail/stages/encoder.py
      - src/ppgail/stages/inputs.py
      - src/ppgail/stages/expert_tracks.py
      - src/ppgail/models
      - src/ppgail/train
      - src/ppgail/data
      - src/ppgail/analysis/__init__.py
      - src/ppgail/analysis/flee.py
      - src/ppgail/analysis/report.py
      - src/ppgail/analysis/style.py
    params:
      - conf/encoder/default.yaml:
    outs:
      - data/encoder/video.pt
  bc:
    cmd: python -m ppgail.stages.bc experiment=demo_video
    deps:
      - src/ppgail/config.py
      - src/ppgail/cli.py
      - src/ppgail/seeding.py
      - src/ppgail/tracking.py
      - src/ppgail/env_setup.py
      - src/ppgail/__init__.py
      - src/ppgail/stages/__init__.py
      - conf/train.yaml
      - conf/paths/default.yaml
      - conf/experiment/demo_video.yaml
      - conf/tracker/mlflow.yaml
      - data/tensors/video.pt
      - src/ppgail/stages/bc.py
      - src/ppgail/stages/inputs.py
      - src/ppgail/stages/expert_tracks.py
      - src/ppgail/models
      - src/ppgail/train
      - src/ppgail/data
      - src/ppgail/analysis/__init__.py
      - src/ppgail/analysis/bc_curves.py
      - src/ppgail/analysis/flee.py
      - src/ppgail/analysis/report.py
      - src/ppgail/analysis/style.py
    params:
      - conf/policy/default.yaml:
      - conf/bc/default.yaml:
    outs:
      - data/bc/video.pt
      - data/bc/video_history.csv
      - data/bc/video_curves.png
  gail:
    cmd: python train.py experiment=demo_video
    deps:
      - src/ppgail/config.py
      - src/ppgail/cli.py
      - src/ppgail/seeding.py
      - src/ppgail/tracking.py
      - src/ppgail/env_setup.py
      - src/ppgail/__init__.py
      - src/ppgail/stages/__init__.py
      - conf/train.yaml
      - conf/paths/default.yaml
      - conf/experiment/demo_video.yaml
      - conf/tracker/mlflow.yaml
      - data/tensors/video.pt
      - data/encoder/video.pt
      - data/bc/video.pt
      - train.py
      - src/ppgail/stages/inputs.py
      - src/ppgail/stages/expert_tracks.py
      - src/ppgail/stages/gail.py
      - src/ppgail/train
      - src/ppgail/models
      - src/ppgail/sim
      - src/ppgail/metrics
      - src/ppgail/analysis
      - src/ppgail/data
      - conf/stabiliser
      - conf/discriminator/per_role.yaml
      - conf/reward/mean.yaml
      - conf/env/video.yaml
      - conf/expert/video.yaml
      - conf/trainer
    params:
      - conf/es/default.yaml:
      - conf/critic/default.yaml:
      - conf/policy/default.yaml:
      - conf/encoder/default.yaml:
      - conf/bc/default.yaml:
      - conf/windows/masked.yaml:
    outs:
      - data/gail/video
  evaluate:
    cmd: python -m ppgail.stages.evaluate experiment=demo_video
    deps:
      - src/ppgail/config.py
      - src/ppgail/cli.py
      - src/ppgail/seeding.py
      - src/ppgail/tracking.py
      - src/ppgail/env_setup.py
      - src/ppgail/__init__.py
      - src/ppgail/stages/__init__.py
      - conf/train.yaml
      - conf/paths/default.yaml
      - conf/experiment/demo_video.yaml
      - conf/tracker/mlflow.yaml
      - data/gail/video
      - data/tensors/video.pt
      - data/encoder/video.pt
      - data/bc/video.pt
      - src/ppgail/stages/evaluate.py
      - src/ppgail/analysis
      - src/ppgail/models
      - src/ppgail/sim
      - src/ppgail/metrics
      - src/ppgail/train
      - src/ppgail/data
      - conf/env/video.yaml
      - conf/expert/video.yaml
    params:
      - conf/evaluate/default.yaml:
      - conf/policy/default.yaml:
    outs:
      - data/evaluate/video
