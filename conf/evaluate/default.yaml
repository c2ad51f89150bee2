# @package _global_
# Stage `python -m ppgail.stages.evaluate` (thesis ch. 6; docs/evaluation.md).
# Which trained policies: `run_id=<MLflow run id>` (the GAIL run; results are logged into it)
# or `checkpoint=<best.pt | last.pt | GAIL run dir>`; with neither, the latest finished GAIL run
# of this expert under paths.gail. Both keys are top-level so the short forms work.
run_id: null
checkpoint: null

evaluate:
  sections: null            # subset of [long_horizon, flee, compare, policy_maps, prediction, leadership, clusters, movies]; null = all
  which: best               # best (by Sinkhorn) or last checkpoint of a GAIL run dir
  episodes: 16              # expert windows whose frame 0 starts the comparison rollouts (§6.1)
  compare_steps: null       # steps of the comparison rollouts; null = train.pert_steps
  mc_samples: 500           # Monte-Carlo rollouts of the trajectory prediction (§6.3)
  mc_window: 0              # index (into the val split, else all windows) of the MC expert window
  map_grid: 41              # grid points per axis of the policy maps (§6.2)
  map_dirs: 16              # neighbour velocity directions averaged per grid point
  map_extent: null          # half width of the map grid in arena units; null = a quarter of the arena
  leadership_steps: 40      # frames of the attention-graph movie (§6.4)
  importance_power: 0.5     # power scaling of the importances for display
  movie_steps: 200          # frames of the expert-vs-policy movie (at most the chained expert clip)
  fps: 10
  clusters: 4               # KMeans / GMM components (§5.4, appendix D)
  cluster_points: 3000      # transitions used for the silhouette score
  # Couzin baseline for experts without a `couzin` node (video): radii in arena units (px),
  # a plain rule-based model, not fitted to the recordings.
  couzin:
    r_repulsion: 20.0
    r_orientation: 80.0
    r_attraction: 300.0
    blind_angle_deg: 90.0
    noise_std: 0.05
    turn_rate: ${env.max_turn}
    boundary: ${env.boundary}
  predator:
    threat_radius: 150.0
    chase_radius: 300.0
    fov_deg: 270.0
    turn_rate: ${env.max_turn}
  # Long-horizon comparison (issue 11; docs/evaluation-metrics.md): every source rolled out for
  # `horizon` steps from `horizon_episodes` validation initial states.
  horizon: 200
  horizon_episodes: 16
  threat_radius: null       # prey closer than this to the predator are "threatened"; null = quantile
  contact_distance: null    # predator-prey contact; null = quantile of the expert distance
  threat_quantile: 0.5      # of the expert's predator -> nearest-prey distance (train windows)
  contact_quantile: 0.05
  feature_k: 3              # same-role neighbours in the encoder-free transition features
  feature_headings: false   # add each neighbour's / partner's heading relative to the focal one (sees alignment)
  flee_radii: [3.0, 8.0]    # arena units: the flee section's radii (prey turning away from a predator this close)
  flee_windows: 256         # validation windows the flee section reads
  feature_points: 2000      # points per side of each feature Sinkhorn / energy evaluation
  feature_repeats: 10       # half splits of the initial states (mean ± sd; the band)
  role_swap: false          # also roll out last.pt's prey with the BC predator and last.pt's predator
                            # with the BC prey (sources bc_predator_gail_prey, gail_predator_bc_prey)
  online: false             # also roll out last.pt's online weights (source gail_online), beside the EMA's
                            # that the run rolls out (gail_last, gail_best and the snapshots)
  start_scales: null        # BC at other noises, one long-horizon source each, e.g. [{predator: 0.5, prey: 1.0}]
                            # (bc_noise_predator0.5_prey1; train.start_scale's shift, no GAIL)
  paired_base: null         # baseline of the paired table (long_horizon_paired.csv): a source name; null = bc_start, else bc
  paired_resamples: 2000    # paired bootstrap resamples over the initial states (95 % percentile interval)
  goal:                     # the chase goal on these starts (ppgail.analysis.goal): long_horizon_goal.csv
    tolerance: {pursuit_alignment_mean: 0.05, threatened_escape_alignment_mean: 0.05}  # |source - expert| <= this
    bands: [contact_rate, nearest_prey_distance_mean]   # inside the expert's half-split band on these starts
    last_share: 0.2         # sustained: the run's snapshots (train.snapshot_every) of its last 20 % of generations
  expert_swap: false        # also roll out last.pt's prey against the Couzin predator rule and last.pt's
                            # predator against Couzin prey (Couzin experts; expert_predator_gail_prey,
                            # gail_predator_expert_prey; ppgail.sim.mixed)
