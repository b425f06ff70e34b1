#!/usr/bin/env bash
# Session 12, after queue_d.sh: the occlusion-aware search rows (realsense, seeds 0-2, all 12
# finished trials of session 10's `occlusion` workdir) on 8 test scenes per split.
source "$(dirname "$0")/t8lib.sh"
t8 occlusion study_occlusion --
