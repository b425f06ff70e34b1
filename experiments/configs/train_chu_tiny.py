"""Chu et al. (one-stage variant, graspjax.planar.chu) on the synthetic ``tiny`` benchmark (CPU smoke run).

``graspjax train --config experiments/configs/train_chu_tiny.py --workdir runs/chu_tiny``
(``--set data.dataset=PATH --set data.tables=TABLES`` for another dataset).
"""

from graspjax.data.pipeline import PipelineConfig
from graspjax.planar.chu import ChuConfig
from graspjax.planar.rectangles import RectLabelConfig
from graspjax.planar.trainer import ChuTrainConfig
from graspjax.avn.trainer import OptimConfig

IMAGE_WH = (256, 144)  # multiples of 16 (the stride-16 anchor grid), 16:9


def get_config(arg: str = "") -> ChuTrainConfig:
  del arg
  return ChuTrainConfig(
    model=ChuConfig(encoder="tiny", width=16, head_width=64, anchor_sizes=(8.0, 14.0, 24.0),
                    anchor_ratios=(0.2, 0.4, 0.8), pos_iou=0.5, neg_iou=0.3),
    labels=RectLabelConfig(friction_threshold=0.4, visibility=True),
    data=PipelineConfig(dataset="data/synthetic_tiny", camera="realsense", split="train", batch_size=8,
                        image_wh=IMAGE_WH, num_workers=0),
    optim=OptimConfig(learning_rate=1e-3, reference_batch=8,
                      schedule="constant", grad_clip_norm=1.0),
    steps=300,
    log_every=10,
    eval_every=100,
    eval_split="val",
    eval_batches=4,
    checkpoint_every=100,
  )
