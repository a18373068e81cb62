# LM-O ablation: the SPD(3) Cholesky variant with Euler angles (supplementary C).
# Everything else as in lmo.yaml (the paper's setting).
#   cov2pose train configs/lmo_euler_spd.yaml data.root=/data/bop/lmo
extends: lmo
name: lmo_euler_spd
model:
  head: euler_spd
trainer:
  out_dir: runs/lmo_euler_spd
