#!/usr/bin/env bash
# Session 12, after queue_c.sh (stopped at its kinect step, for time): the kinect noise
# decomposition's claims first, i.e. clean, i.i.d. and holes on FAS only, for the paper's
# FAS, our FAS at 0.10 m and the released search.
source "$(dirname "$0")/t8lib.sh"
T=(); for s in 0 1 2; do T+=("$(nd kinect iid clean $s)" "$(nd kinect iid fas $s)" "$(nd kinect holes fas $s)"); done
t8 nd_kinect study_noise_decomposition -- "${T[@]}"
t8 nd_kinect_w010 study_noise_decomposition "${W010[@]}" -- "${T[@]}"
t8 nd_kinect_released study_noise_decomposition "${REL[@]}" -- "${T[@]}"
