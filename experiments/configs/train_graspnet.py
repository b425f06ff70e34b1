"""The paper's AVN training on GraspNet-1Billion (Gou et al. 2021, Sec. IV-A).

ResNet-50 (ImageNet init when ``init_from`` names a torchvision ResNet-50 file), pixel
shuffle + 2 DUC blocks, V=60 x A=6 classes on a 72x96 grid of a 384x288 input, L2 loss,
Adam lr 1e-3 / 10 every 20k steps, 60k steps, batch 16, random crop + colour jitter,
bf16 compute. ``train_graspnet.py:kinect`` or ``:realsense`` (default) picks the camera;
``train_graspnet_kinect.py`` / ``train_graspnet_realsense.py`` are the two fixed files.
Data root: ``$GRASPNET_ROOT`` (default ``data/graspnet``) or ``--set data.dataset=...``.
Meant for accelerators (bf16); on a CPU use ``--set model.dtype=float32``. It trains on
``trainval``, all 100 training scenes, as the paper did, with no held-out curve; to watch
one, hold out the validation scenes: ``--set data.split=train --set eval_split=val``.
"""

import os

from graspjax.avn.network import AVNConfig
from graspjax.data.pipeline import PipelineConfig
from graspjax.avn.labels import LabelConfig
from graspjax.avn.losses import LossConfig
from graspjax.avn.trainer import OptimConfig, TrainConfig


def get_config(arg: str = "realsense") -> TrainConfig:
  camera = arg or "realsense"
  if camera not in ("realsense", "kinect"):
    raise ValueError(f"train_graspnet.py: camera must be 'realsense' or 'kinect', got {camera!r}")
  return TrainConfig(
    model=AVNConfig(encoder="resnet50", decoder_widths=(1024, 512), num_views=60, num_angles=6,
                    dtype="bfloat16", modality="rgb"),
    labels=LabelConfig(num_views=60, num_angles=6, grid=(72, 96)),
    data=PipelineConfig(dataset=os.environ.get("GRASPNET_ROOT", "data/graspnet"), camera=camera,
                        split="trainval", batch_size=16, image_wh=(384, 288),
                        labels="store"),  # device-resident grasp tables; workers: the host's cores
    loss=LossConfig(kind="l2"),
    optim=OptimConfig(learning_rate=1e-3, reference_batch=16,
                      schedule="step", decay_every=20_000, decay_factor=0.1),
    steps=60_000,
    log_every=100,
    eval_every=5_000,
    eval_split="",
    eval_batches=64,
    checkpoint_every=2_000,
    init_from=os.environ.get("GRASPJAX_RESNET50_WEIGHTS", ""),
  )
