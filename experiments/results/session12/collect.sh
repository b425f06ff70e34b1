#!/usr/bin/env bash
# Rewrites each t8_ workdir's results.md/csv over all its finished trials (every stage is in
# the store, so nothing reruns) and copies them under experiments/results/session12/.
set -u
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; PY=${PY:-python}; DATA=${DATA:-/work/data/small_test8}
HERE=$(cd "$(dirname "$0")" && pwd)
cd "$SNAP"
for new in "$RUNS"/t8_*; do
  wd=${new##*/t8_}
  [ -d "$new/trials" ] || continue
  case $wd in friction*) study=study_ablation_friction;; visibility) study=study_ablation_visibility;;
    loss) study=study_ablation_loss;; occlusion) study=study_occlusion;; nd_*) study=study_noise_decomposition;; *) continue;; esac
  extra=()
  case $wd in *_released) extra=(--set dump.search=released);; *_w010) extra=(--set "dump.fas.widths=[0.10]");; esac
  [ "$wd" = friction_kinect ] && extra+=(--set train_camera=kinect --set test_camera=kinect)
  mapfile -t only < <($PY -c "
import json, pathlib
for p in sorted(pathlib.Path('$new/trials').glob('*/result.json')):
  print('--only'); print(json.loads(p.read_text())['trial'])")
  RUNS="$RUNS" PYTHONPATH="$SNAP" $PY -m graspjax sweep "$HERE/study_t8.py:$study,$wd" --workdir "$new" \
    --stages "$RUNS/stages" --set frames=8 --set frame_stride=32 --set "dataset=$DATA" "${extra[@]}" \
    --quiet "${only[@]}" | tail -1
  mkdir -p "$HERE/t8_$wd" && cp "$new/results.md" "$new/results.csv" "$HERE/t8_$wd/"
done
