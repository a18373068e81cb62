# LM-O ablation (A): Euclidean regression head, the vectorised spatial covariance through a two-layer MLP.
# Everything else as in lmo.yaml (the paper's setting).
#   cov2pose train configs/lmo_mlp_head.yaml data.root=/data/bop/lmo
extends: lmo
name: lmo_mlp_head
model:
  head: mlp
trainer:
  out_dir: runs/lmo_mlp_head
