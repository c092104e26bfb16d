# EV-MGDispNet on MVSEC indoor_flying, split 1 of Tulyakov et al. (ICCV 2019): train on
# indoor_flying2 and 3, validate on 200 frames of indoor_flying1, test on its other 861 frames
# (docs/datasets.md). The `paper` model and optimiser as on DSEC; what differs is the data:
# 260x346 DAVIS frames, disparities up to 37 px (Tulyakov et al.'s DISPARITY_MAXIMUM), so the
# crop is 240x336 (multiples of 48) and a count window of 1.0 event per pixel (about 90,000
# events, some 50 ms of indoor_flying) instead of DSEC's 16.3. Splits 2 and 3: --set
# data.train_split=split3_train ... ; a synthetic MVSEC-layout tree: the *_full splits.
#   evstereo train configs/mvsec.yaml --data-root /data/MVSEC --out runs/mvsec
#   evstereo evaluate runs/mvsec/checkpoints/best.pt --data /data/MVSEC --split split1_test
name: mvsec
model:
  max_disparity: 48
data:
  root: /data/MVSEC
  dataset: mvsec
  train_split: split1_train
  val_split: split1_val
  test_split: split1_test
  crop: [240, 336]
  num_workers: 8
  representation:
    events_per_pixel: 1.0
train:
  log_every_steps: 50
  checkpoint_every_steps: 2000
