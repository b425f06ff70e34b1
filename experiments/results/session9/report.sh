#!/usr/bin/env bash
# Session 9 tables from the finished sweeps (paired differences and outcome shares).
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python; R=${RUNS:-/work/runs}; OUT=experiments/results/session9; S=--stages=$R/stages
mkdir -p $OUT
{
echo "# Noise decomposition: paired differences (fas - clean; released - paper)"
for c in realsense kinect; do
  for w in nd_$c nd_${c}_released nd_${c}_w010; do
    [ -d $R/$w/trials ] || continue
    echo; echo "## $w: noise on FAS only, minus clean"
    for m in iid z2 correlated holes; do
      echo "model=$m"; $PY experiments/paired_difference.py $R/$w --axis where --pair fas=clean --where-a model=$m --where-b model=iid | tail -n +3
    done
  done
  for ab in nd_${c}_released=nd_$c nd_${c}_w010=nd_$c nd_${c}_released=nd_${c}_w010; do
    a=${ab%=*}; b=${ab#*=}
    [ -d $R/$a/trials ] && [ -d $R/$b/trials ] || continue
    echo; echo "## $c: $a minus $b, same model and noise (seed 0)"
    for mw in iid/clean iid/fas z2/fas correlated/fas holes/fas; do
      echo "$mw"; $PY experiments/paired_difference.py $R/$a $R/$b --axis workdir \
        --where model=${mw%/*} --where where=${mw#*/} --where seed=0 --pair $ab | tail -n +3
    done
  done
done
echo; echo "## seeds pooled (realsense, paper FAS): fas - clean"
for m in iid z2 correlated holes; do
  echo "model=$m"; $PY experiments/paired_difference.py $R/nd_realsense --axis where --pair fas=clean --where-a model=$m --where-b model=iid | tail -n +3
done
echo; echo "## outcomes"
$PY experiments/outcomes.py $(ls -d $R/nd_*/trials/.. ) --axis workdir,model,where,seed $S
} > $OUT/noise_decomposition_pairs.md 2>&1
if [ -d $R/loss/trials ]; then
{ echo "# Loss ablation"; $PY experiments/paired_difference.py $R/loss --axis loss --pair bce=l2 --pair bce=focal --pair focal=l2
  echo; $PY experiments/outcomes.py $R/loss --axis loss $S; echo; $PY experiments/outcomes.py $R/loss --axis loss,seed $S; } > $OUT/loss_pairs.md 2>&1
fi
if [ -d $R/occlusion/trials ]; then
{ echo "# Occlusion"; D="paper grid, no occlusion (default)"
  $PY experiments/paired_difference.py $R/occlusion --axis fas --pair "paper grid, t = 4 cm=$D" \
    --pair "width 0.10 m (released), no occlusion=$D" --pair "width 0.10 m (released), t = unbounded=$D" \
    --pair "width 0.10 m (released), t = unbounded=width 0.10 m (released), no occlusion"
  echo; $PY experiments/outcomes.py $R/occlusion --axis fas $S; } > $OUT/occlusion_pairs.md 2>&1
fi
if [ -d $R/switches/trials ]; then
{ echo "# Switches"; $PY experiments/paired_difference.py $R/switches --axis switch --pair "released search=paper FAS"
  echo; $PY experiments/outcomes.py $R/switches --axis switch $S; } > $OUT/switches_pairs.md 2>&1
fi
for w in loss nd_realsense nd_realsense_released nd_realsense_w010 nd_kinect nd_kinect_released nd_kinect_w010 occlusion switches; do
  [ -f $R/$w/results.md ] && mkdir -p $OUT/$w && cp $R/$w/results.md $R/$w/results.csv $OUT/$w/
done
echo report written
