# LM-O ablation (B): channel covariance (C x C) instead of the spatial one, through the same SPD head.
# Everything else as in lmo.yaml (the paper's setting).
#   cov2pose train configs/lmo_channel_spd.yaml data.root=/data/bop/lmo
extends: lmo
name: lmo_channel_spd
model:
  head: channel_spd
trainer:
  out_dir: runs/lmo_channel_spd
