"""Fang et al.'s point-cloud network (GraspNet baseline) on the synthetic ``small`` benchmark, CPU.

``graspjax train --config experiments/configs/train_pointnet_small.py[:kinect|:realsense]
--workdir runs/pn_small`` (``--set data.dataset=PATH``). The network is the CPU scale of
train_pointnet_tiny.py (2,048 points, 256 seeds, narrower MLPs; the repository: 20,000
points, 1,024 seeds); targets, loss and decoding are the baseline's. No ground-truth
segmentation or workspace crop (``--set targets.crop=gt_workspace`` is the baseline's
ground-truth crop, for training only). Budget: 6,000 steps of 2 frames, the 12,000 frames
the AVN of train_small.py sees (about 16 min on 2 CPU cores: 12.5 frames/s measured).
"""

from graspjax.pointnet.decode import DecodeConfig
from graspjax.pointnet.targets import TargetConfig
from graspjax.pointnet.trainer import DataConfig, PointNetTrainConfig
from graspjax.avn.trainer import OptimConfig

from experiments.configs import train_pointnet_tiny


def _tiny_model():
  return train_pointnet_tiny.TINY_MODEL


def get_config(arg: str = "") -> PointNetTrainConfig:
  camera = arg or "realsense"
  if camera not in ("realsense", "kinect"):
    raise ValueError("train_pointnet_small.py: camera must be 'realsense' or 'kinect', "
                     f"got {camera!r}")
  return PointNetTrainConfig(
    model=_tiny_model(),
    targets=TargetConfig(min_object_points=10, augment=True),
    data=DataConfig(dataset="data/synthetic_small", camera=camera, split="train", batch_size=2,
                    workers=2),
    optim=OptimConfig(learning_rate=1e-3, reference_batch=2,
                      schedule="cosine", warmup_steps=20, grad_clip_norm=10.0),
    decode=DecodeConfig(),
    steps=6000,
    log_every=20,
    checkpoint_every=1000,
    eval_split="val",
    eval_frames=8,
    eval_every=1000,
  )
