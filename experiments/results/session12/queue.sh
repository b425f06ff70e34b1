#!/usr/bin/env bash
# Session 12 (this machine: 2 CPU cores, no GPU): the trained models of sessions 9-11 on twice
# the test scenes. No training: each trial reruns with --set checkpoint=<its own trained
# model in the stage store> on $DATA, `small` with 8 scenes per test split instead of 4:
#   graspjax make-dataset --preset small --out $DATA --set train_scenes=0 \
#     --set test_seen_scenes=8 --set test_similar_scenes=8 --set test_novel_scenes=8
# (make-dataset writes only into an empty folder or one of its own; to skip regenerating
# the 32 identical objects, session 12 first copied small/models, small/grasp_label and
# small/.make_dataset/object_*.done into $DATA and wrote its dataset.json with
# data_tools.make_dataset._check_config for the same config; an empty $DATA gives the same
# files, about 11 minutes later)
# (same seed and objects; every draw is seeded per scene, so scenes 100-103, 130-133 and
# 160-163 are byte-identical to `small`'s and check.py verifies that their per-image AP
# repeats). New workdirs are t8_<old workdir>. SNAP is a checkout of 8c4d0ab (the models'
# code, session 11's queue.sh); rerunning skips every finished stage.
# What ran: step 1 and the first two kinect trials, then queue_b.sh took over (the same
# stage keys, one sweep call per workdir, so the evaluator's caches stay warm).
set -u
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; PY=${PY:-python}; DATA=${DATA:-/work/data/small_test8}
cd "$SNAP"
train_of() { # workdir trial -> the trial's train stage key
  $PY -c "import json,sys; from graspjax.sweep.schema import _safe_name as n
r=json.load(open(sys.argv[1]+'/'+n(sys.argv[2])+'/result.json'))
print(next(s for s in r['stages'] if s.startswith('train-')))" "$RUNS/$1/trials" "$2"
}
t8() { # old-workdir study [--set ...] -- trials...
  local wd=$1 study=$2; shift 2
  local extra=()
  while [ "$1" != "--" ]; do extra+=("$1"); shift; done; shift
  for t in "$@"; do
    local key; key=$(train_of "$wd" "$t") || { echo "=== $wd $t: no finished trial"; continue; }
    echo "=== $(date +%T) t8_$wd $t (model $key)"
    PYTHONPATH="$SNAP" $PY -m graspjax sweep "experiments/configs/$study.py:small" --workdir "$RUNS/t8_$wd" \
      --stages "$RUNS/stages" --set frames=8 --set frame_stride=32 --set "dataset=$DATA" \
      --set "checkpoint=$RUNS/stages/$key/run" "${extra[@]}" --quiet --only "$t" | tail -1
  done
}
nd() { echo "camera=$1__method=AVN(RGB)+FAS__model=$2__where=$3__seed=$4"; }
KIN=(--set train_camera=kinect --set test_camera=kinect)
REL=(--set dump.search=released); W010=(--set "dump.fas.widths=[0.10]")
fr=(); for s in 0 1 2; do fr+=("friction=0.4__seed=$s" "friction=0.8__seed=$s"); done
# 1. friction, both cameras (0.2 has seed 0 only)
t8 friction study_ablation_friction -- "${fr[@]}" "friction=0.2__seed=0"
t8 friction_kinect study_ablation_friction "${KIN[@]}" -- "${fr[@]}"
# 2. realsense noise decomposition, three searches: clean, i.i.d. and z^2 noise on FAS only
for m in iid z2; do
  T=(); for s in 0 1 2; do [ $m = iid ] && T+=("$(nd realsense iid clean $s)"); T+=("$(nd realsense $m fas $s)"); done
  t8 nd_realsense study_noise_decomposition -- "${T[@]}"
  t8 nd_realsense_released study_noise_decomposition "${REL[@]}" -- "${T[@]}"
  t8 nd_realsense_w010 study_noise_decomposition "${W010[@]}" -- "${T[@]}"
done
# 3. the label visibility filter and the loss (realsense)
T=(); for s in 0 1 2; do T+=("visibility=on__seed=$s" "visibility=off__seed=$s"); done
t8 visibility study_ablation_visibility -- "${T[@]}"
T=(); for s in 0 1 2; do for l in bce focal l2; do T+=("loss=${l}__seed=$s"); done; done
t8 loss study_ablation_loss -- "${T[@]}"
# 4. the other two noise models on FAS only (realsense)
for m in correlated holes; do
  T=(); for s in 0 1 2; do T+=("$(nd realsense $m fas $s)"); done
  t8 nd_realsense study_noise_decomposition -- "${T[@]}"
  t8 nd_realsense_released study_noise_decomposition "${REL[@]}" -- "${T[@]}"
  t8 nd_realsense_w010 study_noise_decomposition "${W010[@]}" -- "${T[@]}"
done
