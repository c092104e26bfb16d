# The CPU demo: the `small` EV-MGDispNet on the synthetic `demo` preset (144x192 H x W, disparities
# 0-40 px, four scene families). It trains on every family but `indoor` and is tested on the others'
# test sequences and, apart, on the held-out `indoor` ones (the split names: evstereo.data.splits).
# Only what differs from the defaults (the paper's DSEC recipe) is listed.
# `evstereo demo` trains it for a time budget (10 minutes on CPU); to train it by hand:
#   evstereo synth --preset demo --out data/demo
#   evstereo train configs/demo.yaml --set train.time_budget_s=600 --out runs/demo
name: demo
model:
  preset: small_guided  # `small` reading hints (virtual stack hallucination, docs/guided.md)
data:
  root: data/demo
  train_split: "train:-indoor"
  val_split: ""
  test_split: "test:-indoor"
  crop: null  # whole frames: crops of them cut objects and learn slower (docs/demo.md)
  num_workers: 1
  hints:
    probability: 0.5  # half the samples hinted (a simulated LiDAR or their own proxies), half not
  representation:
    events_per_pixel: 1.085  # 29,998 events at 144x192: the 30,000 of the shipped weights, per pixel
optim:
  lr: 6.0e-3
  warmup_epochs: 1.0
  offset_lr_factor: 1.0  # the recipe docs/demo.md measured; DSEC trains offsets at 0.1x
train:
  batch_size: 2
  val_every_epochs: 0
