#!/usr/bin/env bash
# Builds the reference ("oracle") environment: the official GraspNet-1Billion toolkit,
# graspnetAPI 1.2.11, with grasp_nms. Tests marked `oracle` compare the evaluator, the
# dataset format and grasp NMS against it. The toolkit needs numpy < 1.24, so it lives in its
# own virtual environment, never in the project's.
#
# usage: bash tools/graspnetapi-venv.sh [DIR]
#   DIR defaults to $GRASPNETAPI_VENV, else $HOME/.cache/graspnetapi-venv.
#   The last line printed is the environment's python: export it as GRASPNETAPI_PYTHON.
#   Rerunning on a working environment only prints that line.
set -euo pipefail
dir=${1:-${GRASPNETAPI_VENV:-$HOME/.cache/graspnetapi-venv}}
py=$dir/bin/python
if [ -x "$py" ] && "$py" -c 'import graspnetAPI, grasp_nms' >/dev/null 2>&1; then
  echo "$py"
  exit 0
fi

# open3d loads libusb when it is imported
if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0; then
  (apt-get update -qq && apt-get install -y -qq libusb-1.0-0) >/dev/null 2>&1 \
    || echo "warning: could not install libusb-1.0-0 (open3d may fail to import)" >&2
fi

python3 -m venv "$dir"
"$py" -m pip install -q --upgrade pip >/dev/null
# graspnetAPI's sdist pins numpy==1.20.3, for which Python 3.11 has no wheel: install the
# toolkit without its pins, then a set of versions that work together.
"$py" -m pip install -q --no-deps graspnetAPI==1.2.11
"$py" -m pip install -q numpy==1.23.4 "scipy<1.12" "scikit-image<0.23" "scikit-learn<1.4" \
  "matplotlib<3.9" "opencv-python<4.9" "open3d<0.20" "trimesh<4.5" "h5py<3.12" \
  transforms3d==0.3.1 tqdm Pillow pywavefront cvxopt dill autolab_core
"$py" -m pip install -q grasp_nms==1.0.2
# fail here, with the import error shown, if the environment does not work
"$py" -c 'import graspnetAPI, grasp_nms'
echo "$py"
