# Root config of every ppgail job (train.py and the stages in ppgail.stages).
# Groups (see README "Configuration", docs/configuration.md): pick one option per group on the command line,
# e.g. `python train.py expert=video reward=shaped`, or a whole thesis table with
# `experiment=thesis_video`.
defaults:
  - paths: default
  - env: couzin
  - windows: masked
  - policy: default
  - bc: default
  - encoder: default
  - critic: default
  - es: default
  - trainer: es             # es (thesis Algorithm 1) | ppo (the Couzin experts pick it) | bptt (docs/trainers.md)
  - stabiliser: [ema, es_clip, disc_noise, param_decay]   # multi-select (thesis §4.5)
  - reward: mean
  - discriminator: per_role
  - detector: threshold
  - mot: deepsort
  - identity: default
  - video: default
  - tracker: mlflow
  - evaluate: default
  - _self_                 # before experiment/ablation/debug so their `# @package _global_` values win
  - lever: none             # one signal lever of the chase ablation (conf/lever, docs/trainers.md)
  - expert: couzin_prey     # after lever: an expert may pick its default lever (couzin_prey: prey, couzin_predator_prey: chase)
  - experiment: null
  - ablation: null
  - debug: null
  - override hydra/job_logging: default

seed: 0
device: cpu                  # cpu | cuda (must work where CUDA exists)
threads: 2                   # torch.set_num_threads, set deliberately in every job
resume: false                # continue the last checkpoint of this run dir's MLflow run
run_name: null               # MLflow run name; null = derived from the choices
sweep: null                  # tag for multirun jobs (set by sweep configs)
stabiliser: {}               # scaffold: `stabiliser=[]` leaves an empty node (no stabilisers)


train:
  # The embedded default (`python train.py`) is sized for <= 15 min on 2 CPU cores; the thesis
  # values (appendix C) are in conf/experiment/thesis_*.yaml. See docs/training.md.
  num_generations: 200       # thesis tables 3-5: 3000-4000; 200 x ~2 s + setup ~ 9 min on 2 cores
  performance_eval: 5        # evaluate MMD / Sinkhorn every k generations (table 3)
  checkpoint_every: 10       # last.pt every k generations (metrics are flushed with it)
  gamma: 0.999               # decay factor of ES lr and sigma (param_decay, table 3)
  init_steps: 50             # EMA rollout length (Algorithm 1 line 5); table 3: 500
  init_episodes: 16          # expert initial states of that rollout (windows cut with windows.stride)
  pert_steps: 20             # perturbation rollout length; table 3: 100
  episodes: 2                # expert initial states per perturbation (shared by all members)
  policy_starts: 0.0         # share of those start states taken from the rollout policies' own states
                             # (random frames of line 5's rollout; 0 = the thesis: expert states only)
  eval_batch: 128            # windows per distribution-metric evaluation (capped, see docs)
  baseline_mc: 20            # Monte-Carlo repeats of the expert-vs-expert baseline (§4.6)
  select_on: feat_sinkhorn   # best.pt: lowest worst-role <metric>/band ratio (feat_sinkhorn | feat_energy | sinkhorn | mmd
                             # | long/feat_sinkhorn | long/chase, which need long_eval.every > 0)
  long_eval:                 # in-run long-horizon evaluation on TRAINING states (ppgail.train.long_eval)
    every: 0                 # every k generations (and the last of a run without time budget); 0 = off
    horizon: 200             # steps, as the evaluate stage's judge (evaluate.horizon)
    episodes: 16             # training-split initial states (fixed per run)
    repeats: 3               # half-split repeats of the feature Sinkhorn and its band
    points: 1000             # transitions per half (subsampled; the evaluate stage uses 2000)
    freeze_ratio: null       # stop a role once its long ratio to the band is <= this (1.0 = inside); null = never
    freeze_after: 2          # ... on this many evaluations in a row
    freeze_roles: null       # the roles that may be stopped; null = every role
    turn_radius: 8.0         # long/<role>/turn_share: frames with the target within this (arena units) ...
    turn_windows: 128        # ... on this many fixed training windows (the evaluate stage's flee section); 0 = off
    chase_metrics: [pursuit_alignment_mean, threatened_escape_alignment_mean, contact_rate,
                    nearest_prey_distance_mean, polarization]  # long/chase_band_ratio: the worst of these
                             # |policy - expert| / band and both roles' feat_sinkhorn ratios (select_on=long/chase)
    chase_splits: 20         # reference half splits of those metrics' bands
  final_batches: 10          # held-out verdicts: fresh validation batches per checkpoint (mean +/- sd)
  mmd_bandwidth: null        # RBF bandwidth; null = median heuristic
  sinkhorn_blur: 0.05        # geomloss blur (entropic regularisation scale)
  score_chunk: 256           # windows per encoder/critic call (memory bound of the ES rollout)
  time_budget_s: null        # stop after this many seconds of training (equal wall-clock ablations); null = no limit
  deadline_s: null           # stop the loop this many seconds after the JOB started (simulation, encoder, BC
                             # included), so a whole command fits a wall-clock limit; null = no deadline
  snapshot_every: 0          # k > 0: also keep the rollout policies every k generations (snapshots/g<gen>.pt), so
                             # the evaluate stage judges the last 20 % of training on held-out starts; not in the run key
  run_dir: null              # checkpoints; null = ${paths.gail}/<run_name or expert-confighash>
  bc_weight: 0.0            # >0: ES fitness minus bc_weight x BC MSE of each candidate (BC loss kept); or per role {predator: a, prey: b}
  start_scale: null          # per role, e.g. {predator: 0.5}: the starting (BC) policy's noise row is shifted so its mean
                             # pre-sigmoid action scale on training frames is this (BC leaves the noise untrained); null = as BC left it
  bc_batch: 16               # expert windows of that BC term per generation
  null_fitness: []           # null control: roles whose ES critic fitness is replaced by N(0,1) noise (BC term kept)
  encoder_epochs: 3          # VICReg epochs of the encoder a GAIL job trains when missing (fingerprinted);
                             # null = encoder.epochs, i.e. the encoder stage's encoder

hydra:
  callbacks:
    prepare_store:           # create the MLflow store before parallel multirun jobs start
      _target_: ppgail.tracking.PrepareStoreCallback
  run:
    dir: ${paths.outputs}/runs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: ${paths.outputs}/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
