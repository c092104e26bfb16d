# EV-MGDispNet on DSEC. The defaults are the paper's recipe (section "Parameters in Training") and
# the Concentration Net code's DSEC settings, so this file lists only what differs from them:
# the `paper` model, Adam (0.9, 0.999), weight decay 1e-4, lr 5e-4 (0.1x for the offset/mask
# convolutions), 3 linear warm-up epochs then cosine, batch 16, 100 epochs, crop 432x576 (H x W),
# vertical flips, N_e = 5,000,000 events in 10 MES channels, SyncBatchNorm over the processes.
# MGA: one encoder layer, FFN 256 (the paper's single encoder equation, Eq. 11-12): under bf16
# autocast (train.amp: auto on Ampere and later) 4 pairs per GPU plan at about 15 GiB, so the paper's
# 4 x 24 GB cards train batch 16 (`evstereo plan configs/dsec.yaml --gpus 4 --gpu-memory 24`).
# In float32 or on 16 GB cards: --set train.accumulate_steps=2. Deformable DETR's depth
# (--set model.mga_layers=6 --set model.mga_ffn_channels=1024) needs 80 GB cards, or 40 GB ones with
# --set model.checkpoint_mga=true (docs/gpu.md).
# Four GPUs:  torchrun --nproc_per_node 4 -m evstereo train configs/dsec.yaml --out runs/dsec
# Ablations (paper Table 2) train on 2/3 of the training sequences and validate on the rest:
#   --set data.train_split=ablation_train --set data.val_split=ablation_val
#   --set loss.census_weight=0 | --set model.use_eaa=false | --set model.use_mga=false
name: dsec
data:
  root: /data/DSEC
  train_split: train
  val_split: ""
  num_workers: 8
train:
  log_every_steps: 50
  checkpoint_every_steps: 2000
