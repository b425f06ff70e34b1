#!/usr/bin/env bash
# Session 10 queue (this machine: 2 CPU cores, no GPU), one sweep call after another.
# SNAP: a checkout of 8c4d0ab (the session-9 models' code) with this commit's
# study_ablation_visibility.py and study_ablation_friction.py (they gained the seed axis)
# and data/synthetic_small -> `graspjax make-dataset --preset small`; RUNS: workdirs and the
# shared stage store. Rerunning skips every finished stage.
set -u
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; PY=${PY:-python}
OUT=${OUT:-$(cd "$(dirname "$0")" && pwd)}
cd "$SNAP"
sw() { # study workdir [--set ...] -- trials...
  local study=$1 wd=$2; shift 2
  local extra=() only=()
  while [ "$1" != "--" ]; do extra+=("$1"); shift; done; shift
  for t in "$@"; do only+=(--only "$t"); done
  echo "=== $(date +%T) $study $wd ${extra[*]} :: $*"
  PYTHONPATH="$SNAP" $PY -m graspjax sweep "experiments/configs/$study.py:small" --workdir "$RUNS/$wd" \
    --stages "$RUNS/stages" --set frames=8 --set frame_stride=32 "${extra[@]}" --quiet "${only[@]}"
  echo "=== $(date +%T) done rc=$?"
}
nd() { echo "camera=$1__method=AVN(RGB)+FAS__model=$2__where=$3__seed=$4"; }
ndset() { # camera seed: clean, then each noise model on FAS only
  nd "$1" iid clean "$2"
  for m in iid z2 correlated holes; do nd "$1" $m fas "$2"; done
}
# 1. the loss ablation's third seed
sw study_ablation_loss loss -- "loss=l2__seed=2"
sw study_ablation_loss loss -- "loss=focal__seed=2"
# 2. visibility and friction on the new small (visibility=on is the BCE model of each seed)
sw study_ablation_visibility visibility -- "visibility=on__seed=0" "visibility=off__seed=0"
sw study_ablation_friction friction -- "friction=0.2__seed=0" "friction=0.4__seed=0" "friction=0.8__seed=0"
# 3. seed 2 of the occlusion, switch and decomposition rows (the BCE seed-2 model, no training)
s=2
sw study_occlusion occlusion -- "camera=realsense__fas=paper grid, no occlusion (default)__seed=$s" \
  "camera=realsense__fas=paper grid, t = 4 cm__seed=$s" \
  "camera=realsense__fas=width 0.10 m (released), no occlusion__seed=$s" \
  "camera=realsense__fas=width 0.10 m (released), t = unbounded__seed=$s"
sw study_switches switches -- "camera=realsense__switch=paper FAS__seed=$s" "camera=realsense__switch=released search__seed=$s"
mapfile -t T < <(ndset realsense 2); sw study_noise_decomposition nd_realsense -- "${T[@]}"
# 4. visibility seeds 1-2
sw study_ablation_visibility visibility -- "visibility=on__seed=1" "visibility=off__seed=1"
sw study_ablation_visibility visibility -- "visibility=on__seed=2" "visibility=off__seed=2"
# 5. the released search and the 0.10 m width under noise, realsense seeds 1-2 (no training)
for s in 1 2; do
  mapfile -t T < <(ndset realsense $s)
  sw study_noise_decomposition nd_realsense_released --set dump.search=released -- "${T[@]}"
  sw study_noise_decomposition nd_realsense_w010 --set "dump.fas.widths=[0.10]" -- "${T[@]}"
done
# 6. friction seed 1 at the default and at 0.8 (0.2 did not fit the session); in session 10 the
#    README test command ran alone between steps 5 and 6
sw study_ablation_friction friction -- "friction=0.4__seed=1" "friction=0.8__seed=1"
echo "queue done $(date)"
