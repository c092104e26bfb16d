# The `tiny` synthetic preset and a handful of steps: what the tests and smoke checks run
# (`planes` sequences; the `indoor` ones are held out, as in configs/demo.yaml).
# Only what differs from the defaults (the paper's DSEC recipe) is listed.
#   evstereo synth --preset tiny --out data/tiny
#   evstereo train configs/tiny.yaml --out runs/tiny
name: tiny
model:
  preset: small
data:
  root: data/tiny
  train_split: "ablation_train:-indoor"
  val_split: "ablation_val:-indoor"
  test_split: "test:-indoor"
  crop: null
  num_workers: 0
  representation:
    num_events: 2000
optim:
  lr: 1.0e-3
  warmup_epochs: 0.5
train:
  epochs: 2
  batch_size: 1
  device: cpu
  log_every_steps: 1
  progress: false
