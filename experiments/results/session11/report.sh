#!/usr/bin/env bash
# Session 11 tables from the finished sweeps (paired differences and outcome shares), seeds
# pooled: each difference pairs trials of the same seed on the same test images. Pairs over
# three seeds also carry --over-seeds (each seed's difference; seeds resampled as well).
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python; R=${RUNS:-/work/runs}; OUT=experiments/results/session11; S=--stages=$R/stages
PD="$PY experiments/paired_difference.py"; OC="$PY experiments/outcomes.py"
mkdir -p $OUT
fas_minus_clean() { # workdirs: noise on FAS only minus clean, per noise model
  for w in "$@"; do
    echo; echo "## $w"
    for m in iid z2 correlated holes; do
      echo "model=$m"; $PD $R/$w --axis where --pair fas=clean --where-a model=$m --where-b model=iid --over-seeds | tail -n +3
    done
  done
}
between_searches() { # camera: the three searches against each other, same model, noise and seed
  local c=$1
  for ab in nd_${c}_released=nd_$c nd_${c}_w010=nd_$c nd_${c}_released=nd_${c}_w010; do
    local a=${ab%=*} b=${ab#*=}
    echo; echo "## $a minus $b, same model, noise and seed (seeds pooled)"
    for mw in iid/clean iid/fas z2/fas correlated/fas holes/fas; do
      echo "$mw"; $PD $R/$a $R/$b --axis workdir --where model=${mw%/*} --where where=${mw#*/} --pair $ab --over-seeds | tail -n +3
    done
  done
}
{
echo "# Noise decomposition, kinect, seeds pooled: noise on FAS only minus clean"
fas_minus_clean nd_kinect nd_kinect_released nd_kinect_w010
echo; echo "## nd_kinect: noise on the network input only minus clean"
$PD $R/nd_kinect --axis where --pair network=clean --where model=iid --over-seeds | tail -n +3
between_searches kinect
echo; echo "## outcomes"
$OC $R/nd_kinect $R/nd_kinect_released $R/nd_kinect_w010 --axis workdir,model,where $S
echo; $OC $R/nd_kinect $R/nd_kinect_released $R/nd_kinect_w010 --axis workdir,model,where,seed $S
} > $OUT/noise_decomposition_kinect_pairs.md 2>&1
{ echo "# Friction, realsense (0.2 has seed 0 only: its pairs are seed 0's)"
  $PD $R/friction --axis friction --pair 0.8=0.4 --over-seeds
  for s in 0 1 2; do $PD $R/friction --axis friction --pair 0.8=0.4 --where seed=$s | tail -1; done
  $PD $R/friction --axis friction --pair 0.4=0.2 --pair 0.8=0.2 --where seed=0 | tail -2
  echo; $OC $R/friction --axis friction $S --heldout; echo; $OC $R/friction --axis friction,seed $S --heldout
  if [ -d $R/friction_kinect/trials ]; then
    echo; echo "# Friction, kinect (--set train_camera=kinect --set test_camera=kinect)"
    $PD $R/friction_kinect --axis friction --pair 0.8=0.4 --over-seeds
    for s in 0 1 2; do $PD $R/friction_kinect --axis friction --pair 0.8=0.4 --where seed=$s | tail -1; done
    echo; $OC $R/friction_kinect --axis friction $S --heldout; echo; $OC $R/friction_kinect --axis friction,seed $S --heldout
  fi; } > $OUT/friction_pairs.md 2>&1
# sessions 9-10's three-seed pairs again, with the interval that resamples the seeds too
{ echo "# Three-seed pairs of sessions 9-10, seeds resampled as well as images (--over-seeds)"
  $PD $R/loss --axis loss --pair bce=l2 --pair bce=focal --pair focal=l2 --over-seeds
  echo; $PD $R/visibility --axis visibility --pair on=off --over-seeds
  D="paper grid, no occlusion (default)"
  echo; $PD $R/occlusion --axis fas --pair "paper grid, t = 4 cm=$D" \
    --pair "width 0.10 m (released), no occlusion=$D" --pair "width 0.10 m (released), t = unbounded=$D" \
    --pair "width 0.10 m (released), t = unbounded=width 0.10 m (released), no occlusion" --over-seeds
  echo; $PD $R/switches --axis switch --pair "released search=paper FAS" --over-seeds
  fas_minus_clean nd_realsense nd_realsense_released nd_realsense_w010
  between_searches realsense
} > $OUT/seed_intervals.md 2>&1
for w in friction friction_kinect nd_kinect nd_kinect_released nd_kinect_w010; do
  [ -f $R/$w/results.md ] && mkdir -p $OUT/$w && cp $R/$w/results.md $R/$w/results.csv $OUT/$w/
done
echo report written
# grasps in each noise-decomposition dump before the metric's NMS and top-50 cut
$PY experiments/results/session10/dump_counts.py $R/nd_kinect $R/nd_kinect_released $R/nd_kinect_w010 \
  --stages $R/stages > $OUT/dump_counts_kinect.md 2>&1
