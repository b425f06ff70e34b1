#!/usr/bin/env bash
# Session 11 queue (this machine: 2 CPU cores, no GPU), one sweep call after another.
# SNAP: a checkout of 8c4d0ab (the session-9 models' code) with session 10's
# study_ablation_visibility.py and study_ablation_friction.py (the seed axis) and
# data/synthetic_small -> `graspjax make-dataset --preset small`; RUNS: workdirs and the
# shared stage store (session 9's and 10's stages were still there). Rerunning skips every
# finished stage.
set -u
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; PY=${PY:-python}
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
# 1. friction seed 2 at the default (0.4) and at 0.8
sw study_ablation_friction friction -- "friction=0.4__seed=2" "friction=0.8__seed=2"
# 2. the noise decomposition on kinect, seeds 1-2: paper FAS (this trains the kinect BCE
#    models of seeds 1 and 2), then the released search and the 0.10 m width (no training)
for s in 1 2; do
  mapfile -t T < <(ndset kinect $s)
  sw study_noise_decomposition nd_kinect -- "${T[@]}" "$(nd kinect iid network $s)"
done
for s in 1 2; do
  mapfile -t T < <(ndset kinect $s)
  sw study_noise_decomposition nd_kinect_released --set dump.search=released -- "${T[@]}"
  sw study_noise_decomposition nd_kinect_w010 --set "dump.fas.widths=[0.10]" -- "${T[@]}"
done
# 3. friction 0.2, seeds 1 and 2
sw study_ablation_friction friction -- "friction=0.2__seed=1" "friction=0.2__seed=2"
echo "queue done $(date)"
