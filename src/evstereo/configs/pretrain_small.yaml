# The recipe of the shipped `small-synthetic` weights, v2 (docs/weights.md): `small_guided` (the
# `small` EV-MGDispNet reading hints by virtual stack hallucination, docs/guided.md) on the synthetic
# `demo` preset (four scene families, 144x192, disparities 0-40 px), trained on every family but
# `indoor`, which stays held out. The demo's recipe (per-pixel window, hints on half the samples)
# with density jitter and event dropout, for a time budget (the cosine schedule is fitted to it),
# with a checkpoint every 200 steps so that a stopped run loses little:
#   evstereo synth --preset demo --out data/demo
#   evstereo train configs/pretrain_small.yaml --out runs/pretrain_small
#   evstereo train --resume runs/pretrain_small          # after a stop: continues exactly
#   evstereo evaluate runs/pretrain_small/checkpoints/last.pt --data data/demo --split "test:indoor"
# The measured run (steps, minutes, machine): docs/weights.md.
name: pretrain_small
model:
  preset: small_guided
data:
  root: data/demo
  train_split: "train:-indoor"
  val_split: ""
  test_split: "test:-indoor"
  crop: null
  num_workers: 1
  density_jitter: [0.5, 2.0]  # each sample's window holds 0.5-2x the events (log-uniform)
  event_dropout: 0.3  # each camera drops up to 30 % of its window's events
  hints:
    probability: 0.5  # half the samples hinted (a simulated LiDAR or their own proxies), half not
  representation:
    num_events: null
    events_per_pixel: 1.085  # 29,998 events at 144x192: the 30,000 of the v1 weights, per pixel
optim:
  lr: 6.0e-3
  warmup_epochs: 1.0
  offset_lr_factor: 1.0
train:
  epochs: 1000  # the time budget ends it first
  batch_size: 2
  time_budget_s: 6000
  val_every_epochs: 0
  checkpoint_every_steps: 200
