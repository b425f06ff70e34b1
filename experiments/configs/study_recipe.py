"""The paper's recipe: why the L2 loss the authors trained with scores so low here.

The authors fit the binary grid labels with an unweighted mean-squared error on the raw
network output (``loss.kind=l2``); this library's CPU recipe (``train_small.py``) uses a
weighted BCE instead. Each row starts from the small recipe with the L2 loss and changes
one thing the paper's or the released training does differently, so that a row that
recovers the BCE model's AP names the cause:

* ``l2``: the small recipe with the L2 loss (1,500 steps, Adam 1e-3, cosine, V = 20);
* ``l2, 4x steps``: 6,000 steps (the paper trains 60k at batch 16);
* ``l2, lr 4e-4``: the released configs' learning rate;
* ``l2, V=60``: the paper's 60 views x 6 angles (denser classes, sparser positives);
* ``l2, width 64``: a wider encoder (the paper's is a ResNet-50);
* ``l2, 256x192``: twice the input size (the paper's is 384x288);
* ``bce``: the small recipe as it is (the reference the rows are read against).

  graspjax sweep experiments/configs/study_recipe.py:small
"""

from experiments.configs import study_common as common
from graspjax.sweep import Axis, AxisValue, StudyConfig, TableSpec

L2 = common.train_set("loss", "l2")


def recipe_values(scale: str) -> tuple[AxisValue, ...]:
  if scale not in ("tiny", "small"):
    raise ValueError(f"study_recipe: scale must be one of ('tiny', 'small'), got {scale!r} "
                     "(the graspnet scale trains the paper's recipe itself, train_graspnet.py)")
  steps = 300 if scale == "tiny" else 1500
  return (
    AxisValue("l2", L2),
    AxisValue("l2, 4x steps", L2 + (f"train.steps={4 * steps}",)),
    AxisValue("l2, lr 4e-4", L2 + ("train.optim.learning_rate=0.0004",)),
    AxisValue("l2, V=60", L2 + common.train_set("num_views", 60)),
    AxisValue("l2, width 64", L2 + ("train.model.width=64",)),
    AxisValue("l2, 256x192", L2 + ("train.data.image_wh=[256,192]", "train.labels.grid=[48,64]")),
    AxisValue("bce", ()),
  )


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"recipe_{scale}",
    description="AVN(RGB)+FAS trained with the paper's L2 loss, changing one thing of the "
                "training at a time, against the BCE recipe.",
    base=common.base(scale),
    axes=(Axis("recipe", recipe_values(scale)), common.seed_axis()),
    tables=(TableSpec("AP by recipe", rows=("recipe",), cols=("split", "metric"), metrics=("AP",)),),
    paper="The paper trains with L2 between predicted and ground-truth AVH, Adam 1e-3 decayed "
          "x0.1 every 20k steps, batch 16, 60k steps, V = 60, A = 6, a ResNet-50 at 384x288; "
          "the released configs use Adam 4e-4 decayed x0.8 every 20k steps, batch 8.",
  )
