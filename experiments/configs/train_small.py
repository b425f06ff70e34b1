"""CPU-scale training on the synthetic ``small`` benchmark (ResNet-18, 128x96 input).

``graspjax train --config experiments/configs/train_small.py --workdir runs/small``.
The studies (``study_*.py:small``) train with this file.
"""

from graspjax.avn.network import AVNConfig
from graspjax.data.pipeline import PipelineConfig
from graspjax.avn.labels import LabelConfig
from graspjax.avn.losses import LossConfig
from graspjax.avn.trainer import OptimConfig, TrainConfig

IMAGE_WH = (128, 96)  # AVH grid 24 x 32
VIEWS, ANGLES = 20, 6


def get_config(arg: str = "") -> TrainConfig:
  del arg
  return TrainConfig(
    model=AVNConfig(encoder="resnet18", width=32, decoder_widths=(256, 128), num_views=VIEWS,
                    num_angles=ANGLES, dtype="float32"),
    labels=LabelConfig(num_views=VIEWS, num_angles=ANGLES, grid=(IMAGE_WH[1] // 4, IMAGE_WH[0] // 4)),
    data=PipelineConfig(dataset="data/synthetic_small", camera="realsense", split="train",
                        batch_size=8, image_wh=IMAGE_WH, num_workers=0),
    loss=LossConfig(kind="bce", pos_weight=10.0),
    optim=OptimConfig(learning_rate=1e-3, reference_batch=8,
                      schedule="cosine", warmup_steps=50, grad_clip_norm=1.0),
    steps=1500,
    log_every=20,
    eval_every=250,
    eval_split="val",
    eval_batches=16,
    checkpoint_every=250,
  )
