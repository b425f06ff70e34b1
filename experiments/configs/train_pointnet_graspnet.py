"""Fang et al.'s network at the settings of graspnet/graspnet-baseline, for accelerators.

20,000 points; PointNet++ SA 2048/1024/512/256 (radii 0.04/0.1/0.2/0.3 m, 64/32/16/16
samples), 1,024 seeds, 300 views, crop radius 0.05 m with 64 samples and 4 depths, 12
angles; the baseline's targets (visible label points, a quarter of them, at least 300)
and loss; Adam lr 1e-3, batch 2, 18 epochs of the 25,600 training frames (230,400 steps),
lr x 0.1 at epochs 8, 12 and 16; flip + rotation augmentation. ToleranceNet is not used.
``train_pointnet_graspnet.py:kinect`` or ``:realsense`` (default); data root
``$GRASPNET_ROOT`` (default ``data/graspnet``) or ``--set data.dataset=...``. The
baseline trains with its ground-truth workspace crop (``remove_outlier``): ours does not by
default; ``--set targets.crop=gt_workspace`` restores it (training only; labelled ground truth).
Like the baseline it trains on all 100 training scenes (``trainval``), with no held-out loss;
``--set data.split=train --set eval_split=val`` holds the validation scenes out.
"""

import os

from graspjax.pointnet.decode import DecodeConfig
from graspjax.pointnet.model import PointNetConfig
from graspjax.pointnet.targets import TargetConfig
from graspjax.pointnet.trainer import DataConfig, PointNetTrainConfig
from graspjax.avn.trainer import OptimConfig

STEPS_PER_EPOCH = 25_600 // 2


def get_config(arg: str = "realsense") -> PointNetTrainConfig:
  camera = arg or "realsense"
  if camera not in ("realsense", "kinect"):
    raise ValueError("train_pointnet_graspnet.py: camera must be 'realsense' or 'kinect', "
                     f"got {camera!r}")
  return PointNetTrainConfig(
    model=PointNetConfig(),
    targets=TargetConfig(augment=True),
    data=DataConfig(dataset=os.environ.get("GRASPNET_ROOT", "data/graspnet"), camera=camera,
                    split="trainval", batch_size=2, workers=8, prefetch=8),
    optim=OptimConfig(learning_rate=1e-3, reference_batch=2,
                      schedule="constant", decay_factor=0.1),
    lr_boundaries=tuple(e * STEPS_PER_EPOCH for e in (8, 12, 16)),
    decode=DecodeConfig(collision_detection=True),
    steps=18 * STEPS_PER_EPOCH,
    log_every=100,
    checkpoint_every=5_000,
    eval_split="",
    eval_frames=64,
    eval_every=10_000,
  )
