# EV-MGDispNet on M3ED (1280x720 Prophesee stereo on car, drone and legged robot): train on the
# files M3ED's dataset_list.yaml does not mark as test, validate on the car sequences among them
# (its test files' ground truth is held back). The `paper` model and optimiser as on DSEC; the
# data: 720x1280 frames rectified from each file's calibration, a crop of 432x576 as on DSEC,
# DSEC's density of 16.3 events per pixel (events_per_pixel, about 15 million events at 720x1280).
#   evstereo train configs/m3ed.yaml --data-root /data/M3ED --out runs/m3ed
#   evstereo evaluate runs/m3ed/checkpoints/best.pt --data /data/M3ED --split train:spot
name: m3ed
data:
  root: /data/M3ED
  dataset: m3ed
  train_split: "train"
  val_split: "train:car_urban_day_horse"
  test_split: ""
  num_workers: 8
  representation:
    events_per_pixel: 16.3
train:
  log_every_steps: 50
  checkpoint_every_steps: 2000
