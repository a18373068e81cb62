# LINEMOD-Occlusion (LM-O), the paper's setting: one model per object, trained on the physically-based
# renderings (train_pbr, 90/10 train/validation), tested on the 1214 annotated test images.
#   cov2pose train configs/lmo.yaml data.root=/data/bop/lmo data.objects=[1]
name: lmo
seed: 0
data:
  kind: bop
  name: lmo
  root: null
  objects: [1, 5, 6, 8, 9, 10, 11, 12]  # the 8 LM-O objects of Table 2
  train_splits: [train_pbr]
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
  out_dir: runs/lmo
  max_epochs: 30
  batch_size: 8
  accelerator: auto
  devices: 1  # the paper: 4 GPUs (trainer.devices=4 trainer.strategy=ddp)
  precision: 32-true
