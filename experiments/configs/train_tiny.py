"""Tiny CPU training: the synthetic ``tiny`` benchmark, a one-block ResNet, minutes on a laptop.

``graspjax train --config experiments/configs/train_tiny.py --workdir runs/tiny``
(``--set data.dataset=PATH`` for another dataset; ``--set source=random`` trains on
deterministic random frames, no dataset needed: what the tests use).
"""

from graspjax.avn.network import AVNConfig
from graspjax.data.pipeline import PipelineConfig
from graspjax.avn.labels import LabelConfig
from graspjax.avn.losses import LossConfig
from graspjax.avn.trainer import OptimConfig, RandomDataConfig, TrainConfig

IMAGE_WH = (128, 96)  # 4:3 like the paper's 384x288; AVH grid 24 x 32
VIEWS, ANGLES = 10, 4


def get_config(arg: str = "") -> TrainConfig:
  del arg
  return TrainConfig(
    model=AVNConfig(encoder="tiny", width=16, decoder_widths=(64, 32), num_views=VIEWS,
                    num_angles=ANGLES, dtype="float32"),
    labels=LabelConfig(num_views=VIEWS, num_angles=ANGLES, grid=(IMAGE_WH[1] // 4, IMAGE_WH[0] // 4)),
    data=PipelineConfig(dataset="data/synthetic_tiny", camera="realsense", split="train",
                        batch_size=8, image_wh=IMAGE_WH, num_workers=0),
    loss=LossConfig(kind="bce", pos_weight=10.0),
    optim=OptimConfig(learning_rate=1e-3, reference_batch=8,
                      schedule="cosine", warmup_steps=20, grad_clip_norm=1.0),
    random=RandomDataConfig(frames=4, eval_frames=4),
    steps=300,
    log_every=10,
    eval_every=100,
    eval_split="val",
    eval_batches=8,
    checkpoint_every=100,
  )
