# Root config of every ppgail job (train.py and the stages in ppgail.stages).
# Groups (see README "Configuration"): pick one option per group on the command line,
# e.g. `python train.py expert=video reward=shaped`, or a whole thesis table with
# `experiment=thesis_video`.
defaults:
  - paths: default
  - env: couzin
  - expert: couzin_prey
  - windows: masked
  - policy: default
  - bc: default
  - encoder: default
  - critic: default
  - es: default
  - stabiliser: [ema, es_clip, disc_noise, param_decay]   # multi-select (thesis §4.5)
  - reward: mean
  - discriminator: per_role
  - detector: threshold
  - mot: deepsort
  - tracker: mlflow
  - experiment: null
  - ablation: null
  - debug: null
  - override hydra/job_logging: default
  - _self_

seed: 0
device: cpu                  # cpu | cuda (must work where CUDA exists)
threads: 2                   # torch.set_num_threads, set deliberately in every job
resume: false                # continue the last checkpoint of this run dir's MLflow run
run_name: null               # MLflow run name; null = derived from the choices
sweep: null                  # tag for multirun jobs (set by sweep configs)
stabiliser: {}               # scaffold: `stabiliser=[]` leaves an empty node (no stabilisers)


train:
  num_generations: 150       # thesis tables 3-5: 3000-4000; the embedded default is sized for <=15 min
  performance_eval: 5        # evaluate MMD / Sinkhorn every k generations (table 3)
  checkpoint_every: 10
  gamma: 0.999               # decay factor of lr and sigma (param_decay)
  init_steps: 500            # table 3; capped by the expert episode length
  pert_steps: 100            # table 3
  episodes: 4                # initial states (expert windows) per perturbation
  eval_batch: 256            # windows per distribution-metric evaluation
  baseline_mc: 20            # Monte-Carlo repeats of the expert-vs-expert baseline (§4.6)

hydra:
  run:
    dir: ${paths.outputs}/runs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: ${paths.outputs}/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
