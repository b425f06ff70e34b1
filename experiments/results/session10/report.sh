#!/usr/bin/env bash
# Session 10 tables from the finished sweeps (paired differences and outcome shares), seeds
# pooled: each difference pairs trials of the same seed on the same test images.
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python; R=${RUNS:-/work/runs}; OUT=experiments/results/session10; S=--stages=$R/stages
PD="$PY experiments/paired_difference.py"; OC="$PY experiments/outcomes.py"
mkdir -p $OUT
{
echo "# Noise decomposition, realsense, seeds pooled: noise on FAS only minus clean"
for w in nd_realsense nd_realsense_released nd_realsense_w010; do
  echo; echo "## $w"
  for m in iid z2 correlated holes; do
    echo "model=$m"; $PD $R/$w --axis where --pair fas=clean --where-a model=$m --where-b model=iid | tail -n +3
  done
done
for ab in nd_realsense_released=nd_realsense nd_realsense_w010=nd_realsense nd_realsense_released=nd_realsense_w010; do
  a=${ab%=*}; b=${ab#*=}
  echo; echo "## $a minus $b, same model, noise and seed (seeds pooled)"
  for mw in iid/clean iid/fas z2/fas correlated/fas holes/fas; do
    echo "$mw"; $PD $R/$a $R/$b --axis workdir --where model=${mw%/*} --where where=${mw#*/} --pair $ab | tail -n +3
  done
done
echo; echo "## outcomes"
$OC $R/nd_realsense $R/nd_realsense_released $R/nd_realsense_w010 --axis workdir,model,where $S
echo; $OC $R/nd_realsense $R/nd_realsense_released $R/nd_realsense_w010 --axis workdir,model,where,seed $S
} > $OUT/noise_decomposition_pairs.md 2>&1
{ echo "# Loss ablation"; $PD $R/loss --axis loss --pair bce=l2 --pair bce=focal --pair focal=l2
  echo; $OC $R/loss --axis loss $S --heldout; echo; $OC $R/loss --axis loss,seed $S --heldout; } > $OUT/loss_pairs.md 2>&1
{ echo "# Occlusion"; D="paper grid, no occlusion (default)"
  $PD $R/occlusion --axis fas --pair "paper grid, t = 4 cm=$D" \
    --pair "width 0.10 m (released), no occlusion=$D" --pair "width 0.10 m (released), t = unbounded=$D" \
    --pair "width 0.10 m (released), t = unbounded=width 0.10 m (released), no occlusion"
  echo; $OC $R/occlusion --axis fas $S; echo; $OC $R/occlusion --axis fas,seed $S; } > $OUT/occlusion_pairs.md 2>&1
{ echo "# Switches"; $PD $R/switches --axis switch --pair "released search=paper FAS"
  echo; $OC $R/switches --axis switch $S; echo; $OC $R/switches --axis switch,seed $S; } > $OUT/switches_pairs.md 2>&1
if [ -d $R/visibility/trials ]; then
{ echo "# Visibility"; $PD $R/visibility --axis visibility --pair on=off
  echo; $OC $R/visibility --axis visibility $S --heldout; echo; $OC $R/visibility --axis visibility,seed $S --heldout; } > $OUT/visibility_pairs.md 2>&1
fi
if [ -d $R/friction/trials ]; then
{ echo "# Friction (seed 1 ran for 0.4 and 0.8 only: pairs with 0.2 are seed 0's)"
  $PD $R/friction --axis friction --pair 0.8=0.4
  for s in 0 1; do $PD $R/friction --axis friction --pair 0.8=0.4 --where seed=$s | tail -1; done
  $PD $R/friction --axis friction --pair 0.4=0.2 --pair 0.8=0.2 --where seed=0 | tail -2
  echo; $OC $R/friction --axis friction $S --heldout; echo; $OC $R/friction --axis friction,seed $S --heldout; } > $OUT/friction_pairs.md 2>&1
fi
for w in loss occlusion switches visibility friction nd_realsense nd_realsense_released nd_realsense_w010; do
  [ -f $R/$w/results.md ] && mkdir -p $OUT/$w && cp $R/$w/results.md $R/$w/results.csv $OUT/$w/
done
echo report written
# grasps in each noise-decomposition dump before the metric's NMS and top-50 cut
$PY experiments/results/session10/dump_counts.py $R/nd_realsense $R/nd_realsense_released $R/nd_realsense_w010 \
  --stages $R/stages > $OUT/dump_counts.md 2>&1
