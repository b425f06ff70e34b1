#!/usr/bin/env bash
# Session 12, second form of queue.sh (which ran the friction rows and friction_kinect's
# first trial one sweep call per trial, evaluator caches cold each time): one sweep call per
# workdir through study_t8.py, which gives every trial --set checkpoint=<its own trained
# model>, so the stage keys are queue.sh's and the evaluator's per-model caches stay warm.
source "$(dirname "$0")/t8lib.sh"
# 1. friction on kinect (the rest of queue.sh's step 1)
t8 friction_kinect study_ablation_friction "${KIN[@]}" -- "${fr[@]}"
# 2. realsense noise decomposition, three searches: clean, i.i.d. and z^2 noise on FAS only
T=(); for s in 0 1 2; do T+=("$(nd realsense iid clean $s)" "$(nd realsense iid fas $s)" "$(nd realsense z2 fas $s)"); done
t8 nd_realsense study_noise_decomposition -- "${T[@]}"
t8 nd_realsense_released study_noise_decomposition "${REL[@]}" -- "${T[@]}"
t8 nd_realsense_w010 study_noise_decomposition "${W010[@]}" -- "${T[@]}"
# 3. the label visibility filter and the loss (realsense)
T=(); for s in 0 1 2; do T+=("visibility=on__seed=$s" "visibility=off__seed=$s"); done
t8 visibility study_ablation_visibility -- "${T[@]}"
T=(); for s in 0 1 2; do for l in bce focal l2; do T+=("loss=${l}__seed=$s"); done; done
t8 loss study_ablation_loss -- "${T[@]}"
# 4. the other two noise models on FAS only (realsense)
T=(); for s in 0 1 2; do T+=("$(nd realsense correlated fas $s)" "$(nd realsense holes fas $s)"); done
t8 nd_realsense study_noise_decomposition -- "${T[@]}"
t8 nd_realsense_released study_noise_decomposition "${REL[@]}" -- "${T[@]}"
t8 nd_realsense_w010 study_noise_decomposition "${W010[@]}" -- "${T[@]}"
