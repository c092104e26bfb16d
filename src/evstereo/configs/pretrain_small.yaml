# The recipe of the shipped `small-synthetic` weights (docs/weights.md): the `small` EV-MGDispNet on
# the synthetic `demo` preset (four scene families, 144x192, disparities 0-40 px), trained on every
# family but `indoor`, which stays held out. The demo's recipe, run for a fixed schedule instead of
# a time budget, with a checkpoint every 200 steps so that a stopped run loses little:
#   evstereo synth --preset demo --out data/demo
#   evstereo train configs/pretrain_small.yaml --out runs/pretrain_small
#   evstereo train --resume runs/pretrain_small          # after a stop: continues exactly
#   evstereo evaluate runs/pretrain_small/checkpoints/last.pt --data data/demo --split "test:indoor"
# 4,000 steps (22 epochs) took 66 min on 2 cores of an AMD EPYC (docs/weights.md).
name: pretrain_small
model:
  preset: small
data:
  root: data/demo
  train_split: "train:-indoor"
  val_split: ""
  test_split: "test:-indoor"
  crop: null
  num_workers: 1
  representation:
    num_events: 30000
optim:
  lr: 6.0e-3
  warmup_epochs: 1.0
  offset_lr_factor: 1.0
train:
  batch_size: 2
  max_steps: 4000
  val_every_epochs: 0
  checkpoint_every_steps: 200
