"""GG-CNN on the synthetic ``tiny`` benchmark (CPU smoke run, minutes).

``graspjax train --config experiments/configs/train_ggcnn_tiny.py --workdir runs/ggcnn_tiny``
(``--set data.dataset=PATH --set data.tables=TABLES`` for another dataset; the grasp tables
come from ``graspjax labels build``). Trained from scratch: the paper's GG-CNN row used
Cornell-pretrained weights, which are not available here.
"""

from graspjax.data.pipeline import PipelineConfig
from graspjax.planar.ggcnn import GGCNNConfig, GGCNNDecodeConfig
from graspjax.planar.rectangles import RectLabelConfig
from graspjax.planar.trainer import GGCNNTrainConfig
from graspjax.avn.trainer import OptimConfig

IMAGE_WH = (192, 108)  # 16:9 like the 320x180 frames; GG-CNN takes any size


def get_config(arg: str = "") -> GGCNNTrainConfig:
  del arg
  return GGCNNTrainConfig(
    model=GGCNNConfig(width_scale_px=60.0, target_window=31,
                      decode=GGCNNDecodeConfig(min_distance=2, threshold=0.05, num_peaks=100)),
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
