"""Training: the trainer, its schedule, the run folder, thread policy, DDP and SyncBatchNorm, and the
evaluation of a model over a data set that validation (and the apps above) use."""
