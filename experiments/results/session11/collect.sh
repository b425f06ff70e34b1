#!/usr/bin/env bash
# Rewrites each session-11 workdir's results.md/csv over all its finished trials (no stage
# reruns; a sweep call's results.md covers only that call's --only trials). Env as session 9's.
exec bash "$(dirname "$0")/../session9/collect.sh" friction friction_kinect nd_kinect nd_kinect_released nd_kinect_w010
