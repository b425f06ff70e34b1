#!/usr/bin/env bash
# Rewrites each workdir's results.md/csv over all its finished trials (no stage reruns).
# Arguments: workdir names under $RUNS (default: session 9's).
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; cd "$SNAP"
PY=${PY:-python}
declare -A STUDY=([loss]=study_ablation_loss [occlusion]=study_occlusion [switches]=study_switches
                  [visibility]=study_ablation_visibility [friction]=study_ablation_friction
                  [friction_kinect]=study_ablation_friction)
WDS=("$@"); [ ${#WDS[@]} -gt 0 ] || WDS=(loss occlusion switches nd_realsense nd_realsense_released nd_realsense_w010 nd_kinect nd_kinect_released nd_kinect_w010)
for wd in "${WDS[@]}"; do
  [ -d $RUNS/$wd/trials ] || continue
  study=${STUDY[$wd]:-study_noise_decomposition}
  extra=()
  case $wd in *_released) extra=(--set dump.search=released);; *_w010) extra=(--set "dump.fas.widths=[0.10]");;
    friction_kinect) extra=(--set train_camera=kinect --set test_camera=kinect);; esac
  mapfile -t only < <($PY -c "
import json, pathlib, sys
for p in sorted(pathlib.Path('$RUNS/$wd/trials').glob('*/result.json')):
  print('--only'); print(json.loads(p.read_text())['trial'])")
  PYTHONPATH="$SNAP" $PY -m graspjax sweep experiments/configs/$study.py:small --workdir $RUNS/$wd \
    --stages $RUNS/stages --set frames=8 --set frame_stride=32 "${extra[@]}" --quiet "${only[@]}" | tail -1
done
