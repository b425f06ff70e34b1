#!/usr/bin/env bash
# Session 11, second part: replaces queue.sh's step 3 (friction 0.2, seeds 1-2) with the
# friction rows on kinect, seeds 0-1 at the default (0.4) and at 0.8, which bear on the
# default. It waits until queue.sh reaches step 3, stops it, then runs these sweeps.
# Env as queue.sh; LOG: queue.sh's log.
set -u
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; PY=${PY:-python}; LOG=${LOG:-$RUNS/queue11.log}
until grep -q "study_ablation_friction friction  :: friction=0.2__seed=1" "$LOG"; do sleep 10; done
pkill -f "session11/queue.sh"; pkill -f "study_ablation_friction.py:small --workdir $RUNS/friction "
sleep 5; echo "=== $(date +%T) queue.sh stopped before friction 0.2 seeds 1-2"
cd "$SNAP"
for s in 0 1; do
  echo "=== $(date +%T) friction_kinect seed $s"
  PYTHONPATH="$SNAP" $PY -m graspjax sweep experiments/configs/study_ablation_friction.py:small \
    --workdir "$RUNS/friction_kinect" --stages "$RUNS/stages" --set frames=8 --set frame_stride=32 \
    --set train_camera=kinect --set test_camera=kinect --quiet \
    --only "friction=0.4__seed=$s" --only "friction=0.8__seed=$s"
  echo "=== $(date +%T) done rc=$?"
done
echo "queue_b done $(date)"
