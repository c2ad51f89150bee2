# Every artifact path derives from `root` and `data`: `paths.data=/elsewhere` moves all stage outputs.
# Cached artefacts are content-addressed: `${ppgail.fp:<kind>}` is `-<fingerprint>` of exactly the
# config values (and input files) they are built from (ppgail.data.fingerprint), so
# `windows.length=6` builds data/tensors/<expert>-<other fp>.pt beside the default one. Setting a
# path explicitly (e.g. `paths.tensors=data/tensors/mine.pt`, as dvc.yaml's demo does) uses that
# file, and a file there built from another config is refused with the differing keys named.
root: ${oc.env:PPGAIL_ROOT,.}
data: ${paths.root}/data
outputs: ${paths.root}/outputs
mlflow_uri: sqlite:///${paths.outputs}/mlflow.db
artifacts: ${paths.outputs}/mlartifacts
expert_name: ${expert.name}
tracks: ${paths.data}/tracks/${paths.expert_name}${ppgail.fp:tracks}.parquet
tensors: ${paths.data}/tensors/${paths.expert_name}${ppgail.fp:tensors}.pt
encoder: ${paths.data}/encoder/${paths.expert_name}${ppgail.fp:encoder}.pt
bc: ${paths.data}/bc/${paths.expert_name}${ppgail.fp:bc}.pt
gail: ${paths.data}/gail/${paths.expert_name}
evaluate: ${paths.data}/evaluate/${paths.expert_name}
video: ${paths.data}/video
reports: ${paths.data}/reports/${paths.expert_name}
