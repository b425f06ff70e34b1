"""Large batches: AVN(RGB)+FAS trained at global batches 4x apart, at equal epochs.

The small-scale recipe (``train_small.py``: batch 8, 1,500 steps, Adam lr 1e-3 set for
``optim.reference_batch=8``, 50 warm-up steps, cosine) against batch 32 for 375 steps (the same
12,000 training images), its learning rate scaled by the square-root rule
(``optim.lr_scaling=sqrt``: 2e-3) and the warm-up kept at the same fraction of training.

  graspjax sweep experiments/configs/study_batch.py:small
"""

from graspjax.sweep import Axis, AxisValue, StudyConfig, TableSpec

from experiments.configs import study_common as common

# per scale: (label, global batch, steps, warm-up steps, lr rule, extra overrides); the rows
# of a scale see the same number of training images (8 x 1,500 = 32 x 375 on small)
BATCHES = {
  "tiny": (("8", 8, 300, 20, "none", ()), ("32, sqrt lr", 32, 75, 5, "sqrt", ())),
  "small": (("8", 8, 1500, 50, "none", ()), ("32, sqrt lr", 32, 375, 13, "sqrt", ())),
  # the paper's 16 x 60k (lr / 10 every 20k) against 64 x 15k (every 5k)
  "graspnet": (("16", 16, 60_000, 0, "none", ()),
               ("64, sqrt lr", 64, 15_000, 500, "sqrt", ("train.optim.decay_every=5000",))),
}


def batch_value(label: str, batch: int, steps: int, warmup: int, rule: str, extra=()) -> AxisValue:
  return AxisValue(label, (f"train.data.batch_size={batch}", f"train.steps={steps}",
                           f"train.optim.warmup_steps={warmup}", f"train.optim.lr_scaling={rule}",
                           *extra))


def get_config(scale: str = "small") -> StudyConfig:
  if scale not in BATCHES:
    raise ValueError(f"study scale must be one of {tuple(BATCHES)}, got {scale!r}")
  return StudyConfig(
    name=f"batch_{scale}",
    description="AVN(RGB)+FAS trained at two global batches 4x apart for the same number of "
                "training images, the larger batch with the square-root learning-rate rule.",
    base=common.base(scale),
    axes=(Axis("batch", tuple(batch_value(*b) for b in BATCHES[scale])), common.seed_axis()),
    tables=(TableSpec("AP by global batch", rows=("batch",), cols=("split", "metric"),
                      metrics=("AP",)),),
    paper="The paper trains with batch 16 on 8 GPUs (2 images per GPU) for 60k steps.",
  )
