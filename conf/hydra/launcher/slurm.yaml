# SLURM cluster example (hydra-submitit-launcher):
# `python train.py -m hydra/launcher=slurm 'ablation=glob(*)' seed=0,1,2 device=cuda`.
# Adapt partition / account / time to your cluster; every job is its own MLflow run
# (point paths.mlflow_uri at a store all nodes can reach, e.g. a shared sqlite file or server).
defaults:
  - submitit_slurm
timeout_min: 720
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
partition: null
account: null
name: ppgail-${hydra.job.name}
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
