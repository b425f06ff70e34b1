#!/usr/bin/env bash
# Session 12 tables: each claim of sessions 9-11 on the 4 test scenes per split it was
# measured on (the old workdirs), on 8 per split (the t8_ workdirs of queue.sh: the same
# trained models on `small` with 8 test scenes per split) and on the 4 new scenes per split
# alone (scenes 104-107, 134-137, 164-167: a replication on scenes the claim was not measured on).
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python; R=${RUNS:-/work/runs}; OUT=experiments/results/session12; S=--stages=$R/stages
PD="$PY experiments/paired_difference.py"; OC="$PY experiments/outcomes.py"
NEW=104-107,134-137,164-167
header() { echo "| test scenes | camera | A | B | seeds (A; B) | mean AP A - B | 95% interval | per seed | 95% interval, seeds resampled |"
         echo "|---|---|---|---|---|---|---|---|---|"; }
rows() { # label, then paired_difference arguments
  local label=$1; shift
  $PD "$@" --over-seeds 2>&1 | tail -n +3 | sed "s/^/| $label /"
}
claim() { # title, old workdirs (comma-separated), the pair (A=B) on the old workdirs, then the
          # remaining arguments; the t8_ workdirs' pair prefixes t8_ when --axis workdir
  local title=$1 old=$2 pair=$3; shift 3
  local new=() newpair=$pair w
  for w in ${old//,/ }; do new+=("$R/t8_$w"); done
  [[ " $* " == *" --axis workdir "* ]] && newpair="t8_${pair%%=*}=t8_${pair#*=}"
  local olds=(); for w in ${old//,/ }; do olds+=("$R/$w"); done
  echo; echo "### $title"; header
  rows "4 per split (as measured)" "${olds[@]}" --pair "$pair" "$@"
  rows "8 per split" "${new[@]}" --pair "$newpair" "$@"
  rows "the 4 new per split" "${new[@]}" --pair "$newpair" --scenes $NEW "$@"
}
{
echo "# Sessions 9-11's claims on twice the test scenes (the same trained models)"
claim "Label friction 0.8 - 0.4, realsense" friction 0.8=0.4 --axis friction
claim "Label friction 0.8 - 0.4, kinect" friction_kinect 0.8=0.4 --axis friction
claim "Label visibility filter on - off, realsense" visibility on=off --axis visibility
for p in bce=focal focal=l2 bce=l2; do claim "AVH loss $p, realsense" loss $p --axis loss; done
D="paper grid, no occlusion (default)"; W="width 0.10 m (released), no occlusion"
for ab in "paper grid, t = 4 cm=$D" "$W=$D" "width 0.10 m (released), t = unbounded=$D" \
          "width 0.10 m (released), t = unbounded=$W"; do
  [ -d $R/t8_occlusion/trials ] && claim "occlusion, A=B: $ab (realsense)" occlusion "$ab" --axis fas
done
for mw in iid/clean iid/fas z2/fas correlated/fas holes/fas; do
  for ab in nd_realsense_released=nd_realsense nd_realsense_w010=nd_realsense \
            nd_realsense_released=nd_realsense_w010; do
    a=${ab%=*} b=${ab#*=}
    claim "$a - $b, noise ${mw%/*} on ${mw#*/} (realsense)" "$a,$b" "$ab" --axis workdir \
      --where model=${mw%/*} --where where=${mw#*/}
  done
done
for w in nd_realsense nd_realsense_released nd_realsense_w010; do
  for m in iid z2 correlated holes; do
    claim "$w: noise $m on FAS only - clean" $w fas=clean --axis where --where-a model=$m --where-b model=iid
  done
done
for mw in iid/clean iid/fas holes/fas; do
  for ab in nd_kinect_released=nd_kinect nd_kinect_w010=nd_kinect nd_kinect_released=nd_kinect_w010; do
    a=${ab%=*} b=${ab#*=}
    [ -d $R/t8_$a/trials ] && [ -d $R/t8_$b/trials ] || continue
    claim "$a - $b, noise ${mw%/*} on ${mw#*/} (kinect)" "$a,$b" "$ab" --axis workdir \
      --where model=${mw%/*} --where where=${mw#*/}
  done
done
for w in nd_kinect nd_kinect_released nd_kinect_w010; do
  [ -d $R/t8_$w/trials ] || continue
  for m in iid holes; do
    claim "$w: noise $m on FAS only - clean" $w fas=clean --axis where --where-a model=$m --where-b model=iid
  done
done
echo; echo "## AP and outcomes per row, 8 test scenes per split"
for w in friction friction_kinect visibility loss occlusion; do
  a=${w%_kinect}; [ $w = occlusion ] && a=fas
  [ -d $R/t8_$w/trials ] && { echo; $OC $R/t8_$w --axis $a $S; }
done
for c in realsense kinect; do
  wds=(); for w in nd_$c nd_${c}_released nd_${c}_w010; do [ -d $R/t8_$w/trials ] && wds+=($R/t8_$w); done
  [ ${#wds[@]} -gt 0 ] && { echo; $OC "${wds[@]}" --axis workdir,model,where $S; }
done
echo; echo "## The old test images repeat exactly (check.py)"
$PY experiments/results/session12/check.py $R
} > $OUT/more_scenes.md 2>&1
echo "report written: $OUT/more_scenes.md"
