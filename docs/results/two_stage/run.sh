#!/usr/bin/env bash
# Two stages on the benchmark (docs/RECIPE.md section 7b): for each object, boxes from the whole-image model's
# test estimates (`cov2pose boxes`), a crop model trained on ground-truth-box crops with centre jitter 0.15,
# evaluated on crops around the first stage's boxes (and, as the upper bound, around the ground truth's).
# Usage: run.sh DATA OUT   (DATA: `cov2pose benchmark`'s data folder; OUT: a new folder). Resumable: each
# step is skipped when its output exists, training resumes (trainer.resume=auto). One job, 2 threads.
# The whole-image estimates are the committed ones of docs/results/benchmark_round4 (the same poses and
# cameras as any rendering of benchmark.yaml's seed 0); `cov2pose benchmark demo.second_stage.enabled=true`
# runs both stages in one command instead.
set -euo pipefail
DATA=$1 OUT=$2
R4=$(cd "$(dirname "$0")/../benchmark_round4" && pwd)
export OMP_NUM_THREADS=2 MKL_NUM_THREADS=2 MPLBACKEND=Agg
for N in 2 3 4 1; do
  if [ "$N" = 1 ]; then CSV=$R4/levers/results_tw3.csv; else CSV=$R4/results_obj00000$N.csv; fi
  D=$OUT/obj$N
  mkdir -p "$D"
  [ -f "$D/boxes.json" ] || cov2pose boxes "$CSV" "$DATA" "$D/boxes.json"
  [ -d "$D/crops" ] || cov2pose crop "$DATA" "$D/crops" --objects $N --size 224 --jitter 0.15 --no-progress
  F=$(python -c "import json; print(json.load(open('$D/crops/crop_info.json'))['focal'])")
  [ -d "$D/crops_det" ] || cov2pose crop "$DATA" "$D/crops_det" --objects $N --size 224 --splits test \
      --focal "$F" --detections "$D/boxes.json" --no-progress
  cov2pose train benchmark data.root="$D/crops" "data.objects=[$N]" data.cache_dir="$D/cache" \
      "model.input_size=[224,224]" trainer.out_dir="$D/run" trainer.resume=auto trainer.progress_bar=false
  for T in crops crops_det; do
    [ -f "$D/eval_$T/results_uncropped.csv" ] && continue
    cov2pose evaluate "$D/run/obj_00000$N" --data "$D/$T" --split test --out "$D/eval_$T" --no-progress
    cov2pose crop "$DATA" "$D/$T" --uncrop "$D/eval_$T/results.csv"
    python -m cov2pose.analysis.error_split "$DATA" "$D/eval_$T/results_uncropped.csv" > "$D/eval_$T/error_split.txt"
  done
done
