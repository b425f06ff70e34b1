"""Large batches: AVN(RGB)+FAS trained at global batches 4x apart, at equal epochs.

The small-scale recipe (``train_small.py``: batch 8, 1,500 steps, Adam lr 1e-3 set for
``optim.reference_batch=8``, 50 warm-up steps, cosine) against batch 32 for 375 steps (the same
12,000 training images), its learning rate scaled by the square-root rule
(``optim.lr_scaling=sqrt``: 2e-3) and the warm-up kept at the same fraction of training.

  graspjax sweep experiments/configs/study_batch.py:small
"""

from graspjax.sweep import Axis, AxisValue, StudyConfig, TableSpec

from experiments.configs import study_common as common

# (label, global batch, steps, warm-up steps, lr rule); 8 x 1,500 = 32 x 375 images
BATCHES = (("8", 8, 1500, 50, "none"), ("32, sqrt lr", 32, 375, 13, "sqrt"))


def batch_value(label: str, batch: int, steps: int, warmup: int, rule: str) -> AxisValue:
  return AxisValue(label, (f"train.data.batch_size={batch}", f"train.steps={steps}",
                           f"train.optim.warmup_steps={warmup}", f"train.optim.lr_scaling={rule}"))


def get_config(scale: str = "small") -> StudyConfig:
  if scale == "graspnet":
    raise ValueError("study_batch is a small/tiny study (the paper's batch is 16 on 8 GPUs)")
  return StudyConfig(
    name=f"batch_{scale}",
    description="AVN(RGB)+FAS trained at global batch 8 and 32 for the same number of "
                "training images, the larger batch with the square-root learning-rate rule.",
    base=common.base(scale),
    axes=(Axis("batch", tuple(batch_value(*b) for b in BATCHES)), common.seed_axis()),
    tables=(TableSpec("AP by global batch", rows=("batch",), cols=("split", "metric"),
                      metrics=("AP",)),),
    paper="The paper trains with batch 16 on 8 GPUs (2 images per GPU) for 60k steps.",
  )
