#!/usr/bin/env bash
# The session-9 sweeps (this machine: 2 CPU cores, no GPU); one sweep call per row group.
# SNAP: a checkout of 8c4d0ab whose data/synthetic_small is `graspjax make-dataset --preset
# small`; RUNS: where the workdirs and the shared stage store go. Rerunning skips what is done.
# Seed 2 of L2, focal and the occlusion, switch and decomposition rows is listed but did not fit the
# session (see RESULTS.md).
set -u
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; PY=${PY:-python}
cd "$SNAP"
sw() { # study workdir [--set ...] -- trials...
  local study=$1 wd=$2; shift 2
  local extra=() only=()
  while [ "$1" != "--" ]; do extra+=("$1"); shift; done; shift
  for t in "$@"; do only+=(--only "$t"); done
  PYTHONPATH="$SNAP" $PY -m graspjax sweep "experiments/configs/$study.py:small" --workdir "$RUNS/$wd" \
    --stages "$RUNS/stages" --set frames=8 --set frame_stride=32 "${extra[@]}" --quiet "${only[@]}"
}
nd() { echo "camera=$1__method=AVN(RGB)+FAS__model=$2__where=$3__seed=$4"; }
ndset() { # camera seed: clean, then each noise model on FAS only
  nd "$1" iid clean "$2"
  for m in iid z2 correlated holes; do nd "$1" $m fas "$2"; done
}
cheap() { # seed: occlusion, switches and (seeds > 0) the decomposition, realsense; no training
  local s=$1
  sw study_occlusion occlusion -- "camera=realsense__fas=paper grid, no occlusion (default)__seed=$s" \
    "camera=realsense__fas=paper grid, t = 4 cm__seed=$s" \
    "camera=realsense__fas=width 0.10 m (released), no occlusion__seed=$s" \
    "camera=realsense__fas=width 0.10 m (released), t = unbounded__seed=$s"
  sw study_switches switches -- "camera=realsense__switch=paper FAS__seed=$s" "camera=realsense__switch=released search__seed=$s"
  if [ "$s" != 0 ]; then mapfile -t T < <(ndset realsense "$s"); sw study_noise_decomposition nd_realsense -- "${T[@]}"; fi
}
sw study_ablation_loss loss -- "loss=bce__seed=0"
for cam in realsense kinect; do
  mapfile -t T < <(ndset $cam 0)
  sw study_noise_decomposition nd_$cam -- "${T[@]}" "$(nd $cam iid network 0)"
  sw study_noise_decomposition nd_${cam}_released --set dump.search=released -- "${T[@]}"
  sw study_noise_decomposition nd_${cam}_w010 --set "dump.fas.widths=[0.10]" -- "${T[@]}"
done
cheap 0
for s in 0 1 2; do
  for l in bce l2 focal; do
    [ "$s$l" = 0bce ] || sw study_ablation_loss loss -- "loss=${l}__seed=$s"
    [ "$l" = bce ] && [ "$s" != 0 ] && cheap $s
  done
done
