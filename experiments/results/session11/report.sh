#!/usr/bin/env bash
# Session 11 tables from the finished sweeps (paired differences and outcome shares), seeds
# pooled: each difference pairs trials of the same seed on the same test images.
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python; R=${RUNS:-/work/runs}; OUT=experiments/results/session11; S=--stages=$R/stages
PD="$PY experiments/paired_difference.py"; OC="$PY experiments/outcomes.py"
mkdir -p $OUT
{
echo "# Noise decomposition, kinect, seeds pooled: noise on FAS only minus clean"
for w in nd_kinect nd_kinect_released nd_kinect_w010; do
  echo; echo "## $w"
  for m in iid z2 correlated holes; do
    echo "model=$m"; $PD $R/$w --axis where --pair fas=clean --where-a model=$m --where-b model=iid | tail -n +3
  done
done
echo; echo "## nd_kinect: noise on the network input only minus clean"
$PD $R/nd_kinect --axis where --pair network=clean --where model=iid | tail -n +3
for ab in nd_kinect_released=nd_kinect nd_kinect_w010=nd_kinect nd_kinect_released=nd_kinect_w010; do
  a=${ab%=*}; b=${ab#*=}
  echo; echo "## $a minus $b, same model, noise and seed (seeds pooled)"
  for mw in iid/clean iid/fas z2/fas correlated/fas holes/fas; do
    echo "$mw"; $PD $R/$a $R/$b --axis workdir --where model=${mw%/*} --where where=${mw#*/} --pair $ab | tail -n +3
  done
done
echo; echo "## outcomes"
$OC $R/nd_kinect $R/nd_kinect_released $R/nd_kinect_w010 --axis workdir,model,where $S
echo; $OC $R/nd_kinect $R/nd_kinect_released $R/nd_kinect_w010 --axis workdir,model,where,seed $S
} > $OUT/noise_decomposition_kinect_pairs.md 2>&1
{ echo "# Friction"
  $PD $R/friction --axis friction --pair 0.8=0.4 --pair 0.4=0.2 --pair 0.8=0.2
  for s in 0 1 2; do echo "seed $s"; $PD $R/friction --axis friction --pair 0.8=0.4 --pair 0.4=0.2 --pair 0.8=0.2 --where seed=$s | tail -3; done
  echo; $OC $R/friction --axis friction $S --heldout; echo; $OC $R/friction --axis friction,seed $S --heldout; } > $OUT/friction_pairs.md 2>&1
for w in friction nd_kinect nd_kinect_released nd_kinect_w010; do
  [ -f $R/$w/results.md ] && mkdir -p $OUT/$w && cp $R/$w/results.md $R/$w/results.csv $OUT/$w/
done
echo report written
# grasps in each noise-decomposition dump before the metric's NMS and top-50 cut
$PY experiments/results/session10/dump_counts.py $R/nd_kinect $R/nd_kinect_released $R/nd_kinect_w010 \
  --stages $R/stages > $OUT/dump_counts_kinect.md 2>&1
