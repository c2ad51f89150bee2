_target_: ppgail.tracking.NullTracker
