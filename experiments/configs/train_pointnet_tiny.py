"""Fang et al.'s point-cloud network (GraspNet baseline), CPU smoke scale on the ``tiny`` benchmark.

``graspjax train --config experiments/configs/train_pointnet_tiny.py --workdir runs/pn_tiny``
(``--set data.dataset=PATH``; ``:kinect`` / ``:realsense`` picks the camera).
Scale: 2,048 input points (baseline 20,000); SA 512/256/128/64 centres (2048/1024/512/256),
16-32 samples per ball (64/32/16/16), MLPs a quarter to half as wide, 256 seeds (1024), crop
16 samples (64), 300 views x 12 angles x 4 depths as in the repository.
"""

from graspjax.pointnet.decode import DecodeConfig
from graspjax.pointnet.model import PointNetConfig
from graspjax.pointnet.targets import TargetConfig
from graspjax.pointnet.trainer import DataConfig, PointNetTrainConfig
from graspjax.avn.trainer import OptimConfig

TINY_MODEL = PointNetConfig(
  num_points=2048,
  sa_points=(512, 256, 128, 64),
  sa_radii=(0.04, 0.1, 0.2, 0.3),
  sa_samples=(32, 16, 16, 16),
  sa_mlps=((32, 32, 64), (64, 64, 128), (64, 64, 128), (64, 64, 128)),
  fp_mlps=((128, 128), (128, 128)),
  crop_samples=16,
  crop_mlp=(32, 64, 128),
  operation_widths=(64, 64),
)


def get_config(arg: str = "") -> PointNetTrainConfig:
  camera = arg or "realsense"
  return PointNetTrainConfig(
    model=TINY_MODEL,
    targets=TargetConfig(min_object_points=10, augment=True),
    data=DataConfig(dataset="data/synthetic_tiny", camera=camera, split="train", batch_size=2,
                    workers=2),
    optim=OptimConfig(learning_rate=1e-3, reference_batch=2,
                      schedule="cosine", warmup_steps=10, grad_clip_norm=10.0),
    decode=DecodeConfig(),
    steps=200,
    log_every=10,
    checkpoint_every=100,
    eval_split="val",
    eval_frames=4,
    eval_every=100,
  )
