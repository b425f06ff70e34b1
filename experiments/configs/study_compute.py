"""A compute curve: AP against training compute for the AVN and for Fang et al.

Both trained on RealSense at three budgets, a third, one and three times their small-scale
recipe (AVN: batch 8 for 500 / 1,500 / 4,500 steps; Fang et al.: batch 2 for 2,000 / 6,000 /
18,000 steps), seed 0, so that a reader sees whether the gap between them closes with
compute. Each budget is a new training; the 1x rows are the main table's trainings (the
same train stage).

  graspjax sweep experiments/configs/study_compute.py:small
"""

from experiments.configs import study_common as common
from graspjax.sweep import StudyConfig, TableSpec, Trial

BUDGETS = (1 / 3, 1, 3)
STEPS = {"tiny": (300, 300), "small": (1500, 6000)}  # (AVN, Fang et al.) at 1x
BATCH = {"avn": 8, "pointnet": 2}


def trials(scale: str) -> tuple[Trial, ...]:
  if scale not in STEPS:
    raise ValueError(f"study_compute: scale must be one of {tuple(STEPS)}, got {scale!r}")
  avn_steps, fang_steps = STEPS[scale]
  rows = []
  fang = common.comparator_row("pointnet", scale)
  for factor in BUDGETS:
    for label, overrides, steps, batch in (
        ("AVN(RGB)+FAS", ("source=avn",) + common.train_set("modality", "rgb"), avn_steps, BATCH["avn"]),
        (fang.label, fang.overrides, fang_steps, BATCH["pointnet"])):
      n = round(steps * factor)
      budget = f"{factor:g}x" if factor >= 1 else "1/3x"
      extra = () if factor == 1 else (f"train.steps={n}",)
      rows.append(Trial(f"method={label}__budget={budget}",
                        overrides + extra + ("train_camera=realsense", "test_camera=realsense", "seed=0"),
                        (("method", label), ("budget", budget), ("images", str(n * batch)))))
  return tuple(rows)


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"compute_{scale}",
    description="AVN(RGB)+FAS and Fang et al.'s point-cloud network trained at a third, one "
                "and three times their recipe's steps (RealSense, seed 0).",
    base=common.base(scale),
    trials=trials(scale),
    tables=(TableSpec("AP by training budget", rows=("method", "budget", "images"),
                      cols=("split", "metric"), metrics=("AP",)),),
    paper="The paper trains the AVN for 60k steps at batch 16 (960k images) and does not state "
          "the training length of Fang et al.'s network.",
  )
