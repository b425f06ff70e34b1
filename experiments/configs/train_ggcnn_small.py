"""GG-CNN on the synthetic ``small`` benchmark (CPU; the main table's GG-CNN row).

``graspjax train --config experiments/configs/train_ggcnn_small.py --workdir runs/ggcnn_small``
(``--set data.camera=kinect`` for the other camera). Trained from scratch: the paper's
GG-CNN row used Cornell-pretrained weights, which are not available here. Budget: 1,000 steps
of 8 frames (8,000 frames, two thirds of the AVN's 12,000: its target rasterising makes a
step about 0.8 s on 2 CPU cores, about 14 min in all).
"""

from graspjax.data.pipeline import PipelineConfig
from graspjax.planar.ggcnn import GGCNNConfig, GGCNNDecodeConfig
from graspjax.planar.rectangles import RectLabelConfig
from graspjax.planar.trainer import GGCNNTrainConfig
from graspjax.avn.trainer import OptimConfig

IMAGE_WH = (320, 180)  # the frames' own size (GG-CNN is fully convolutional)


def get_config(arg: str = "") -> GGCNNTrainConfig:
  del arg
  return GGCNNTrainConfig(
    model=GGCNNConfig(width_scale_px=100.0, target_window=41,
                      decode=GGCNNDecodeConfig(min_distance=3, threshold=0.05, num_peaks=100)),
    labels=RectLabelConfig(friction_threshold=0.4, visibility=True),
    data=PipelineConfig(dataset="data/synthetic_small", camera="realsense", split="train", batch_size=8,
                        image_wh=IMAGE_WH, num_workers=0),
    optim=OptimConfig(learning_rate=1e-3, reference_batch=8,
                      schedule="cosine", warmup_steps=50, grad_clip_norm=1.0),
    steps=1000,
    log_every=20,
    eval_every=500,
    eval_split="val",
    eval_batches=16,
    checkpoint_every=500,
  )
