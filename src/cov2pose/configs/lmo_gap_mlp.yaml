# LM-O ablation: the first-order baseline, global average pooling + MLP (no covariance).
# Everything else as in lmo.yaml (the paper's setting).
#   cov2pose train configs/lmo_gap_mlp.yaml data.root=/data/bop/lmo
extends: lmo
name: lmo_gap_mlp
model:
  head: gap_mlp
trainer:
  out_dir: runs/lmo_gap_mlp
