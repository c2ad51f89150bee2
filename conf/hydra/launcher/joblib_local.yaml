# Local parallel jobs: `python train.py -m hydra/launcher=joblib_local 'ablation=glob(*)' threads=1`.
# Each job is its own process and MLflow run; keep n_jobs x threads <= your cores.
defaults:
  - joblib
n_jobs: 2
backend: loky
prefer: processes
