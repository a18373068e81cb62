# Cambridge Landmarks, absolute camera pose regression (supplementary, "Additional Results on APR"): the same
# network, loss and SPD(4) Cholesky decoder, trained on a scene's camera poses (world-to-camera R, t in metres)
# and scored by PoseNet's median translation (m) and rotation (deg) errors.
#   cov2pose train configs/cambridge.yaml data.root=/data/CambridgeLandmarks data.scene=KingsCollege
name: cambridge
seed: 0
data:
  kind: cambridge
  name: cambridge
  root: null
  scene: KingsCollege  # KingsCollege | OldHospital | ShopFacade | StMarysChurch
  objects: [0]  # one model per scene; the "object" is the scene
  train_splits: [train]
  test_split: test
  val_fraction: 0.1
  augment: true
  num_workers: 4
model:
  backbone: tf_efficientnet_b6
  pretrained: true
  input_size: [528, 528]
  head: spd
  head_dtype: float64
optim:
  lr: 1.0e-4
  stiefel_lr: 1.0e-2
  plateau_factor: 0.5
  plateau_patience: 4
trainer:
  out_dir: runs/cambridge
  max_epochs: 30
  batch_size: 8
