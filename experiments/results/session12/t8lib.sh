# Shared by queue_b.sh, queue_c.sh and queue_d.sh (sourced): one sweep call per workdir
# through study_t8.py, which gives every trial --set checkpoint=<its own trained model>.
set -u
SNAP=${SNAP:-/work/snap4}; RUNS=${RUNS:-/work/runs}; PY=${PY:-python}; DATA=${DATA:-/work/data/small_test8}
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
cd "$SNAP"
t8() { # old-workdir study [--set ...] -- trials...
  local wd=$1 study=$2; shift 2
  local extra=() only=()
  while [ "$1" != "--" ]; do extra+=("$1"); shift; done; shift
  for t in "$@"; do only+=(--only "$t"); done
  echo "=== $(date +%T) t8_$wd ${extra[*]} :: $*"
  RUNS="$RUNS" PYTHONPATH="$SNAP" $PY -m graspjax sweep "$HERE/study_t8.py:$study,$wd" \
    --workdir "$RUNS/t8_$wd" --stages "$RUNS/stages" --set frames=8 --set frame_stride=32 \
    --set "dataset=$DATA" "${extra[@]}" --quiet "${only[@]}" | tail -1
  echo "=== $(date +%T) done"
}
nd() { echo "camera=$1__method=AVN(RGB)+FAS__model=$2__where=$3__seed=$4"; }
KIN=(--set train_camera=kinect --set test_camera=kinect)
REL=(--set dump.search=released); W010=(--set "dump.fas.widths=[0.10]")
fr=(); for s in 0 1 2; do fr+=("friction=0.4__seed=$s" "friction=0.8__seed=$s"); done
