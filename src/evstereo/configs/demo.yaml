# The CPU demo: the `small` EV-MGDispNet on the synthetic `demo` preset (192x144, disparities 0-40 px,
# four scene families). It trains on every family but `indoor` and is tested on the others' test
# sequences and, apart, on the held-out `indoor` ones (the split names: evstereo.data.splits).
# `evstereo demo` trains it for a time budget (10 minutes on CPU); to train it by hand:
#   evstereo synth --preset demo --out data/demo
#   evstereo train configs/demo.yaml --set train.time_budget_s=600 --out runs/demo
name: demo
seed: 0
model:
  preset: small
loss:
  census_weight: 0.1
data:
  root: data/demo
  train_split: "train:-indoor"
  val_split: ""
  test_split: "test:-indoor"
  crop: null  # whole 192x144 frames: crops of them cut objects and learn slower (docs/demo.md)
  vflip_probability: 0.5
  num_workers: 1
  representation:
    num_channels: 10
    window: count
    num_events: 30000
    tau_us: 50000.0
optim:
  lr: 6.0e-3
  warmup_epochs: 1.0
train:
  epochs: 100
  batch_size: 2
  device: auto
  log_every_steps: 10
  val_every_epochs: 0
