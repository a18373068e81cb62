#!/bin/bash
# The shipped `cov2pose benchmark` recipe (both stages, seed 0, views and budget unchanged) on four meshes
# the project never used in development (prepare_meshes.py): the cereal box (obj 1) and the soda can (obj 2)
# are the targets, the milk carton and the lemon share their scenes as the benchmark's four objects do.
# One benchmark run per target and head, one after the other (each alone on the machine); the later runs
# take the first one's rendering (the folder claimed for the benchmark by the project's own write rule,
# then the rendering hard-linked in: its stamp is found and nothing is rendered again) and its cached
# frozen features (data.cache_dir).
# A finished run (its report.md) is skipped, so the script resumes.
#     bash docs/results/unseen_objects/run.sh MESHES OUT
set -u
MESHES=$(realpath "$1"); OUT=$(realpath -m "$2")
COMMON=("synth.objects=[]"
  "synth.meshes=[$MESHES/cereal/cereal.obj,$MESHES/can/can.obj,$MESHES/milk/milk.obj,$MESHES/lemon/lemon.obj]"
  "synth.symmetries={cereal: 'discrete:z:2', can: none}"  # see README.md: what the prints leave
  "data.cache_dir=$OUT/feature_cache")
FIRST=$OUT/spd_obj1
CLAIM='import sys; from cov2pose._files import claim_output_dir; claim_output_dir(sys.argv[1], "benchmark")'
for leg in spd:1 spd:2 gap_mlp:1 gap_mlp:2; do
  head=${leg%%:*}; obj=${leg##*:}; run=$OUT/${head}_obj$obj
  [ -f "$run/report.md" ] && continue
  if [ "$run" != "$FIRST" ] && [ ! -d "$run/data" ]; then
    python -c "$CLAIM" "$run" && cp -al "$FIRST/data" "$run/data"
  fi
  echo "== $(date -u +%H:%M:%S) $head obj $obj"
  cov2pose benchmark --out "$run" --no-progress "${COMMON[@]}" "data.objects=[$obj]" "model.head=$head" \
    > "$OUT/${head}_obj$obj.log" 2>&1
  echo "== $(date -u +%H:%M:%S) $head obj $obj: exit $?"
done
