# SPEED+ spacecraft pose estimation (supplementary, "Additional Results on SPEED+"): trained on the synthetic
# train split (90/10 train/validation), evaluated on lightbox/test (or sunlamp/test with --split) with the
# SPEED+ scores E_T, E_R and E_pose. The paper's input resolution is 768 x 512.
#   cov2pose train configs/speedplus.yaml data.root=/data/speedplus
name: speedplus
seed: 0
data:
  kind: speedplus
  name: speedplus
  root: null
  objects: [0]  # one spacecraft (Tango)
  train_splits: [synthetic/train]
  test_split: lightbox/test
  val_fraction: 0.1
  augment: true
  num_workers: 4
model:
  backbone: tf_efficientnet_b6
  pretrained: true
  input_size: [512, 768]
  head: spd
  pool_to: null  # a 16 x 24 feature map: N = 384 (set e.g. [8, 12] for a smaller head, supplementary E)
  head_dtype: float64
optim:
  lr: 1.0e-4
  stiefel_lr: 1.0e-2
  plateau_factor: 0.5
  plateau_patience: 4
trainer:
  out_dir: runs/speedplus
  max_epochs: 30
  batch_size: 8
