"""Chu et al. (one-stage variant, graspjax.planar.chu) on the synthetic ``small`` benchmark (CPU;
the main table's Chu row): ResNet-18 encoder, trained from scratch.

``graspjax train --config experiments/configs/train_chu_small.py --workdir runs/chu_small``
(``--set data.camera=kinect`` for the other camera).
"""

from graspjax.data.pipeline import PipelineConfig
from graspjax.planar.chu import ChuConfig
from graspjax.planar.rectangles import RectLabelConfig
from graspjax.planar.trainer import ChuTrainConfig
from graspjax.avn.trainer import OptimConfig

IMAGE_WH = (320, 176)  # multiples of 16 (the stride-16 anchor grid), about the frames' 320x180


def get_config(arg: str = "") -> ChuTrainConfig:
  del arg
  return ChuTrainConfig(
    model=ChuConfig(encoder="resnet18", width=32, head_width=128, anchor_sizes=(10.0, 16.0, 28.0),
                    anchor_ratios=(0.2, 0.4, 0.8), pos_iou=0.5, neg_iou=0.3),
    labels=RectLabelConfig(friction_threshold=0.4, visibility=True),
    data=PipelineConfig(dataset="data/synthetic_small", camera="realsense", split="train", batch_size=8,
                        image_wh=IMAGE_WH, num_workers=0),
    optim=OptimConfig(learning_rate=1e-3, reference_batch=8,
                      schedule="cosine", warmup_steps=50, grad_clip_norm=1.0),
    steps=1500,
    log_every=20,
    eval_every=250,
    eval_split="val",
    eval_batches=16,
    checkpoint_every=250,
  )
