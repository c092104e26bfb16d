# The `tiny` synthetic preset and a handful of steps: what the tests and smoke checks run
# (`planes` sequences; the `indoor` ones are held out, as in configs/demo.yaml).
#   evstereo synth --preset tiny --out data/tiny
#   evstereo train configs/tiny.yaml --out runs/tiny
name: tiny
seed: 0
model:
  preset: small
loss:
  census_weight: 0.1
data:
  root: data/tiny
  train_split: "ablation_train:-indoor"
  val_split: "ablation_val:-indoor"
  test_split: "test:-indoor"
  crop: null
  vflip_probability: 0.5
  num_workers: 0
  representation:
    num_channels: 10
    window: count
    num_events: 2000
    tau_us: 50000.0
optim:
  lr: 1.0e-3
  warmup_epochs: 0.5
train:
  epochs: 2
  batch_size: 1
  device: cpu
  log_every_steps: 1
  progress: false
