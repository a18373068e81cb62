# LM-O ablation (C): the SPD output mapped to the tangent space (LogEig) and regressed there.
# Everything else as in lmo.yaml (the paper's setting).
#   cov2pose train configs/lmo_log_tangent.yaml data.root=/data/bop/lmo
extends: lmo
name: lmo_log_tangent
model:
  head: log_tangent
trainer:
  out_dir: runs/lmo_log_tangent
