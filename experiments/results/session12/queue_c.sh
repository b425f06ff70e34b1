#!/usr/bin/env bash
# Session 12, after queue_b.sh (whose noise-decomposition calls found no trial: study_t8.py
# then looked for the trials' raw names instead of their folder names; fixed): the
# realsense noise decomposition, then (if time allowed) the kinect one.
source "$(dirname "$0")/t8lib.sh"
# 1. realsense noise decomposition, three searches: clean, i.i.d. and z^2 noise on FAS only,
#    then the other two noise models
for models in "iid z2" "correlated holes"; do
  T=(); for s in 0 1 2; do
    for m in $models; do [ $m = iid ] && T+=("$(nd realsense iid clean $s)"); T+=("$(nd realsense $m fas $s)"); done
  done
  t8 nd_realsense study_noise_decomposition -- "${T[@]}"
  t8 nd_realsense_released study_noise_decomposition "${REL[@]}" -- "${T[@]}"
  t8 nd_realsense_w010 study_noise_decomposition "${W010[@]}" -- "${T[@]}"
done
# 2. the same on kinect
T=(); for s in 0 1 2; do T+=("$(nd kinect iid clean $s)"); for m in iid z2 correlated holes; do T+=("$(nd kinect $m fas $s)"); done; done
t8 nd_kinect study_noise_decomposition -- "${T[@]}"
t8 nd_kinect_released study_noise_decomposition "${REL[@]}" -- "${T[@]}"
t8 nd_kinect_w010 study_noise_decomposition "${W010[@]}" -- "${T[@]}"
