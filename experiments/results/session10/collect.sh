#!/usr/bin/env bash
# Rewrites each session-10 workdir's results.md/csv over all its finished trials (no stage
# reruns; a sweep call's results.md covers only that call's --only trials).
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; cd "$SNAP"
PY=${PY:-python}
declare -A STUDY=([loss]=study_ablation_loss [occlusion]=study_occlusion [switches]=study_switches
                  [visibility]=study_ablation_visibility [friction]=study_ablation_friction)
for wd in loss occlusion switches visibility friction nd_realsense nd_realsense_released nd_realsense_w010; do
  [ -d $RUNS/$wd/trials ] || continue
  study=${STUDY[$wd]:-study_noise_decomposition}
  extra=()
  case $wd in *_released) extra=(--set dump.search=released);; *_w010) extra=(--set "dump.fas.widths=[0.10]");; esac
  mapfile -t only < <($PY -c "
import json, pathlib
for p in sorted(pathlib.Path('$RUNS/$wd/trials').glob('*/result.json')):
  print('--only'); print(json.loads(p.read_text())['trial'])")
  PYTHONPATH="$SNAP" $PY -m graspjax sweep experiments/configs/$study.py:small --workdir $RUNS/$wd \
    --stages $RUNS/stages --set frames=8 --set frame_stride=32 "${extra[@]}" --quiet "${only[@]}" | tail -1
done
