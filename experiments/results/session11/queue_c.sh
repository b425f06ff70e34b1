#!/usr/bin/env bash
# Session 11, third part: the kinect friction rows' seed 2, after queue_b.sh (the README test
# command ran beside it). Env as queue_b.sh.
set -u
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; PY=${PY:-python}; LOG=${LOG:-$RUNS/queue11b.log}
until grep -q "queue_b done" "$LOG"; do sleep 10; done
cd "$SNAP"
echo "=== $(date +%T) friction_kinect seed 2"
PYTHONPATH="$SNAP" $PY -m graspjax sweep experiments/configs/study_ablation_friction.py:small \
  --workdir "$RUNS/friction_kinect" --stages "$RUNS/stages" --set frames=8 --set frame_stride=32 \
  --set train_camera=kinect --set test_camera=kinect --quiet \
  --only "friction=0.4__seed=2" --only "friction=0.8__seed=2"
echo "=== $(date +%T) done rc=$?"
