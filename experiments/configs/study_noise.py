"""Depth-noise study: Gaussian noise on the test depth, RGB vs depth vs RGB-D AVN input, and Fang et al.

One AVN per input modality (trained on clean data), tested with noise of several standard
deviations added to every valid test depth pixel; FAS always uses the (noisy) depth. The
paper compared RGBD-Grasp with Fang et al. under noise, not these inputs (see ``paper``); the
point-cloud network's trials (``pointnet__noise=S__seed=N``) make that comparison, its cloud
built from the same noisy depth.

  graspjax sweep experiments/configs/study_noise.py:small
"""

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common

SIGMAS = (0.0, 0.002, 0.005, 0.01, 0.02)  # metres


def point_cloud_trials(scale: str) -> tuple[Trial, ...]:
  """Fang et al.'s point-cloud network (the paper's noise comparator; its cloud comes from
  the noisy depth) at every noise level and seed, where its config exists at ``scale``."""
  row = common.comparator_row("pointnet", scale)
  if row is None:
    return ()
  return tuple(Trial(f"pointnet__noise={s:g}__seed={seed}",
                     row.overrides + (f"test_depth_noise={s}", f"seed={seed}"),
                     (("modality", row.label), ("noise", f"{s:g}"), ("seed", str(seed))))
               for s in SIGMAS for seed in common.SEEDS)


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"noise_{scale}",
    description="AP (mean over seen/similar/novel, percent) against the std of Gaussian "
    "noise added to the test depth (metres), for AVNs fed RGB, depth or RGB-D.",
    base=common.base(scale),
    axes=(
      Axis("modality", tuple(AxisValue(m, common.train_set("modality", m))
                             for m in ("rgb", "depth", "rgbd"))),
      Axis("noise", tuple(AxisValue(f"{s:g}", (f"test_depth_noise={s}",)) for s in SIGMAS)),
      common.seed_axis(),
    ),
    trials=tuple(Trial(f"random__noise={s:g}", ("source=random", f"test_depth_noise={s}"),
                       (("modality", "random"), ("noise", f"{s:g}"))) for s in SIGMAS)
    + point_cloud_trials(scale),
    tables=(TableSpec("AP (mean of splits) vs test-depth noise std [m]", rows=("modality",),
                      cols=("noise",), metrics=("AP",), splits=("mean",)),
            TableSpec("AP per split", rows=("modality", "noise"), cols=("split",),
                      metrics=("AP",))),
    plots=(PlotSpec("ap_vs_noise", kind="line", x="noise", series="modality", metric="AP",
                    splits=("mean", "seen", "novel"), title="AP vs depth noise",
                    xlabel="test depth noise std [m]"),),
    paper="The paper adds Gaussian noise to the test depth at one level and compares "
    "RGBD-Grasp with Fang et al.'s point-cloud network (Table I): Fang et al. loses 3-5 AP, "
    "RGBD-Grasp about 1. It does not compare RGB, depth and RGB-D inputs to the AVN; this "
    "study does, with every pipeline's FAS on the same noisy depth.",
  )
