# One MLflow run per job; store and artifacts under outputs/ (DESIGN.md "Tracking").
_target_: ppgail.tracking.MlflowTracker
uri: ${paths.mlflow_uri}
artifacts: ${paths.artifacts}
experiment: ppgail
