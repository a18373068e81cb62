# The CPU benchmark (`cov2pose benchmark`): LM-O-like synthetic views at CPU scale, rendered end to end from
# a seed (the same scenes and poses for the same seed on any machine; the digest in dataset_info.json says
# whether two renderings are byte-identical: round 3's of 2026-12-19 and one of 2026-12-22 were not, their
# poses and the test images compared were; docs/results/benchmark_round4/levers/), one model per object.
# - data: four objects — the duck (textured), a cup (rotationally symmetric about z, declared in
#   models_info.json as BOP does: symmetries_continuous), a bunny of one colour (no texture) and a printed
#   box (a 60 x 40 x 90 mm cuboid whose print alone breaks its half-turn symmetries: none declared, so the
#   plain loss must read the print; added after the measurements in docs/RECIPE.md); LINEMOD-like
#   views (upper hemisphere, every azimuth, +-45 degrees about the optical axis), two occluders with object
#   visibility down to 0.3, random backgrounds, noise and blur; 12,000 training and 300 test images, JPEG.
# - recipe: the CPU recipe of docs/RECIPE.md (what won on this benchmark): the frozen early stages of the
#   ImageNet EfficientNet-Lite0 run once per image (data.cache_features), its last three stages train with
#   the head (one stage: ~66 degrees of rotation error after 4 epochs, two: ~30, three: 24 after 2 of 4
#   epochs), Adam at 1e-3 with a warm-up and a cosine decay that ends with the budget, the symmetry-aware
#   rotation loss (plain eq. 10 for objects without symmetries).
# - two stages (docs/RECIPE.md, section 7b): the whole-image model (3 epochs) is the detector, a second
#   model per object (4 epochs) is trained on 224 x 224 crops around jittered ground-truth boxes and tested
#   on crops around the first stage's estimates; results.csv and metrics.json score the second stage's poses
#   in the source images, results_first_stage.csv / metrics.json's first_stage the whole image's. Four-object
#   mean ADD(-S) at seed 0 on a 2-core CPU: 3 + 4 epochs (~30 min per object) 80.4%, against 64.2 for the
#   paper's whole-image single stage at 8 epochs (29-33 min; demo.second_stage.enabled=false runs it, and
#   `cov2pose train benchmark` trains it).
name: benchmark
seed: 0
synth:
  objects: [duck, cup, bunny_plain, printed_box]
  n_train: 12000
  n_test: 300
  width: 320
  height: 240
  write_depth: true  # depth/ for the VSD of the BOP AR (training reads RGB only)
  occluders: 2
  workers: 2
  rgb_format: jpg
  scene:
    elevation: [0.0, 90.0]
    azimuth: [0.0, 360.0]
    inplane: [-45.0, 45.0]
    apparent_size: [0.35, 0.55]
    min_visib_fract: 0.3
data:
  kind: bop
  name: synthetic
  root: null  # set by `cov2pose benchmark` to DIR/data
  objects: [1, 2, 3, 4]
  train_splits: [train_pbr]
  test_split: test
  targets_only: true
  min_visib_fract: 0.3
  augment: false  # features are cached
  cache_features: true
  eval_points: 1000
model:
  backbone: efficientnet_lite0
  pretrained: imagenet-lite0
  input_size: [192, 256]
  head: spd
  spd_dims: null  # automatic: 48 -> 32 -> 16 -> 8 -> 4
  head_dtype: float64
  trainable_stages: 3
loss:
  kind: symmetric
  # eq. 10 adds radians to translations normalised by the training range (~200-300 mm per axis): at 1 a
  # millimetre of translation costs 6-10x less than a millimetre that a small rotation moves the duck's
  # points by (30.6 mm from a random axis on average), while ADD(-S) charges both alike; at 3, at the same
  # budget, ADD(-S) rose from 41.3 to 63.7% (duck), 91.3 to 94.3 (cup), 30.0 to 36.3 (bunny_plain) and 43.3
  # to 62.3 (printed_box): mean 51.5 -> 64.2% (docs/RECIPE.md, section 1)
  translation_weight: 3.0
optim:
  lr: 1.0e-3
  stiefel_lr: 1.0e-1  # the SPD head's spatial frame must move (docs/RECIPE.md, section 6)
  schedule: cosine
trainer:
  out_dir: cov2pose-benchmark/run
  max_epochs: 8  # a single stage (cov2pose train): 29-33 min per object on the 2-core CPU of 2026-12-22
  batch_size: 32
  accelerator: cpu
  log_every_n_steps: 20
demo:
  quick:  # `cov2pose benchmark --quick`: a smoke run of both stages (~10 min on a 2-core CPU, low accuracy)
    - synth.n_train=600
    - synth.n_test=60
    - trainer.max_epochs=1
    - demo.second_stage.overrides=[trainer.max_epochs=1]
  second_stage:  # `cov2pose benchmark`: 3 + 4 epochs, ~30 min per object on the same CPU
    enabled: true
    first_stage_overrides: [trainer.max_epochs=3]  # the whole-image model: the detector
    overrides: [trainer.max_epochs=4]  # the crop model (at the first stage's recipe otherwise)
