# The CPU demo (`cov2pose demo`): the same network, loss, optimizer and engine as the paper's configs, sized
# for a 2-core CPU in a few minutes:
# - data: a synthetic BOP dataset rendered on the CPU, one object (the duck) large in view, no occluders,
#   views from a restricted part of the view sphere (see synth.scene);
# - backbone: the ImageNet-pretrained EfficientNet-Lite0 that PyPI ships, at 256 x 192 (a 6 x 8 feature map,
#   so a 48 x 48 spatial covariance); its early stages are frozen and run once per image
#   (data.cache_features), its last stage and head convolution train with the SPD head.
# - budget: caching an image costs about as much as seven training epochs over it, and the head overfits
#   a small set (no augmentation on cached features), so many images and few epochs beat few images and
#   many epochs at the same CPU time; Adam at 3e-3 converges faster than 1e-3 here.
name: demo
seed: 0
synth:
  objects: [duck]
  n_train: 6000
  n_test: 200
  width: 256
  height: 192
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
  trainable_stages: 1  # the last stage (and conv_head) of the backbone trains
optim:
  lr: 3.0e-3
  stiefel_lr: 1.0e-2
  # schedule: plateau (the default; it does not fire within 13 epochs, so the rate stays 3e-3): a warm-up +
  # cosine decay scored lower at this budget (67.5% vs 73-78.5%; docs/RECIPE.md), the run is still learning
trainer:
  out_dir: cov2pose-demo/run
  max_epochs: 13
  batch_size: 32
  accelerator: cpu
  log_every_n_steps: 10
demo:
  quick:  # `cov2pose demo --quick`: fewer images and epochs (about a minute; checks the pipeline, low accuracy)
    - synth.n_train=800
    - synth.n_test=100
    - trainer.max_epochs=12
