# The CPU demo (`cov2pose demo`): the same network, loss, optimizer and engine as the paper's configs, sized
# for a 2-core CPU in a few minutes:
# - data: a synthetic BOP dataset rendered on the CPU, one object (the duck) large in view, no occluders,
#   views from a restricted part of the view sphere (see synth.scene);
# - backbone: the ImageNet-pretrained EfficientNet-Lite0 that PyPI ships, at 256 x 192 (a 6 x 8 feature map,
#   so a 48 x 48 spatial covariance); its early stages are frozen and run once per image
#   (data.cache_features), its last two stages and head convolution train with the SPD head.
# - budget (docs/RECIPE.md, section 4): two trainable stages learn these views in 3 epochs (94% ADD(-S) on
#   6,000 images; one trainable stage reached 71.5% after 13 epochs, in more time); a warm-up + cosine decay
#   that ends with the budget lets 5,000 images do what 6,000 at a constant rate do; Adam at 3e-3.
name: demo
seed: 0
synth:
  objects: [duck]
  n_train: 5000
  n_test: 200
  width: 256
  height: 192
  write_depth: true  # depth/ for the VSD of the BOP AR (training reads RGB only)
  occluders: 0
  workers: 2
  scene:  # views: a 90-degree azimuth slice of the upper hemisphere, +-15 degrees about the optical axis
    elevation: [20.0, 60.0]
    azimuth: [-45.0, 45.0]
    inplane: [-15.0, 15.0]
    apparent_size: [0.55, 0.7]
data:
  kind: bop
  name: synthetic
  root: null  # set by `cov2pose demo` to DIR/data
  objects: [1]
  train_splits: [train_pbr]
  test_split: test
  targets_only: false
  augment: false  # features are cached, so no photometric augmentation
  cache_features: true
  eval_points: 1000
model:
  backbone: efficientnet_lite0
  pretrained: imagenet-lite0
  input_size: [192, 256]
  head: spd
  spd_dims: null  # automatic: 48 -> 32 -> 16 -> 8 -> 4
  pool_to: null
  head_dtype: float64
  freeze_backbone: false
  trainable_stages: 2  # the last two stages (and conv_head) of the backbone train
optim:
  lr: 3.0e-3
  # 10x the paper's 1e-2: at 1e-2 a Riemannian step moves each BiMap by ~0.6% of its norm, Adam ~4% of a
  # backbone kernel, so the head's spatial frame stays near its random start and the seed decides the score
  # (docs/RECIPE.md, section 6: 3 seeds 28.5 / 72.0 / 48.0% at 1e-2, 53.5 / 67.5 / 63.0% at 1e-1)
  stiefel_lr: 1.0e-1
  schedule: cosine  # a linear warm-up, then a cosine decay to 0 at the last step
trainer:
  out_dir: cov2pose-demo/run
  max_epochs: 3
  batch_size: 32
  accelerator: cpu
  log_every_n_steps: 10
demo:
  quick:  # `cov2pose demo --quick`: 150 + 30 images x 2 epochs (checks the pipeline in under a minute; ~0% ADD(-S))
    - synth.n_train=150
    - synth.n_test=30
    - trainer.max_epochs=2
