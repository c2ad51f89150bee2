# Every artifact path derives from `root` and `data`: `paths.data=/elsewhere` moves all stage outputs.
root: ${oc.env:PPGAIL_ROOT,.}
data: ${paths.root}/data
outputs: ${paths.root}/outputs
mlflow_uri: sqlite:///${paths.outputs}/mlflow.db
artifacts: ${paths.outputs}/mlartifacts
expert_name: ${expert.name}
tracks: ${paths.data}/tracks/${paths.expert_name}.parquet
tensors: ${paths.data}/tensors/${paths.expert_name}.pt
encoder: ${paths.data}/encoder/${paths.expert_name}.pt
bc: ${paths.data}/bc/${paths.expert_name}.pt
gail: ${paths.data}/gail/${paths.expert_name}
evaluate: ${paths.data}/evaluate/${paths.expert_name}
video: ${paths.data}/video
reports: ${paths.data}/reports/${paths.expert_name}
