# YCB-Video (YCB-V), the paper's setting: one model per object, trained on the real training videos plus the
# pbr renderings (90/10 train/validation), 20 epochs; ADD(-S), AUC of ADD-S and AUC of ADD(-S).
#   cov2pose train configs/ycbv.yaml data.root=/data/bop/ycbv data.objects=[1]
name: ycbv
seed: 0
data:
  kind: bop
  name: ycbv
  root: null
  objects: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21]
  train_splits: [train_real, train_pbr]
  test_split: test
  targets_only: false
  val_fraction: 0.1
  min_visib_fract: 0.1
  augment: true
  num_workers: 4
model:
  backbone: tf_efficientnet_b6  # ImageNet weights: timm hub, or model.weights=/path/to/b6.safetensors offline
  pretrained: true
  weights: null
  input_size: [528, 528]  # 17 x 17 feature map -> 289 x 289 spatial covariance
  head: spd
  spd_dims: null  # automatic sizes, N -> ... -> 4 over 4 BiMap + ReEig layers (models.auto_spd_dims)
  pool_to: null
  reeig_eps: 1.0e-4
  head_dtype: float64
  freeze_backbone: false
loss:
  weight: 1.0e-3  # lambda
optim:
  lr: 1.0e-4  # Adam, Euclidean parameters
  stiefel_lr: 1.0e-2  # Riemannian step + QR retraction, BiMap weights
  plateau_factor: 0.5
  plateau_patience: 4
trainer:
  out_dir: runs/ycbv
  max_epochs: 20
  batch_size: 8
  accelerator: auto
  devices: 1  # the paper: 4 GPUs (trainer.devices=4 trainer.strategy=ddp)
  precision: 32-true
