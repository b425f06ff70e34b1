"""Depth-noise decomposition: noise on the network input only, on FAS only, or on both.

The depth-noise study (study_noise.py) puts i.i.d. Gaussian noise on the test depth that
both the AVN and FAS read. This study separates the two reads (``noise_on``: the dump's
network input comes from one dataset, the depth FAS searches and the cell depths from
another) and replaces the i.i.d. noise with structured sensor-like models
(graspjax/sweep/noise.py):

* ``iid``: Gaussian, std 10 mm on every valid pixel (study_noise.py's 0.01 level);
* ``z2``: Gaussian with ``sigma(z) = 2 mm + 0.032 z^2`` (10 mm at 0.5 m, the scenes' working
  distance; structured light / stereo);
* ``correlated``: a Gaussian field of std 10 mm, correlation length 8 px at 320x180 (about
  17 mm on the table at 0.5 m; 32 px at 1280x720): smooth warps rather than jitter;
* ``holes``: depth dropped (set invalid) at depth edges (3x3 range > 30 mm, probability
  0.8) and on dark surfaces (luminance < 0.15, probability 0.7).

Methods: AVN(RGB)+FAS and AVN(depth)+FAS, each camera's model trained on that camera's
clean frames, with the seeds of study_common.SEEDS (one at ``tiny``). The ``clean`` column
of every noise model is the same noise-free trial (shared stages: computed once).

AVN(RGB) never reads depth, which saves dumps without losing a measurement: its
``network`` column is run once, for ``iid``, as the control that must equal ``clean``
(the same FAS on the same clean depth; '-' for the other models), and its ``both`` trials
run the ``fas`` trials' stages (the same RGB to the network, the same noisy depth to FAS:
the same inputs, so one dump). At ``small`` this leaves 114 dumps and evaluations
(instead of 156) and 12 trainings (RGB and depth AVNs per camera and seed; the RGB ones
are study_main's, the realsense depth ones study_noise's when they share a stage store).

  graspjax sweep experiments/configs/study_noise_decomposition.py:small \\
    --stages runs/sweeps/stages --set frames=4 --set frame_stride=64
"""

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common

SIGMA = 0.01
"""Std [m] of the iid and correlated models (study_noise.py's 0.01 level)."""


def noise_models(scale: str) -> tuple[AxisValue, ...]:
  """One level per model (see the module docstring). The correlation length is in pixels of
  the depth image, so it scales with the image width (320 px at tiny/small, 1280 at graspnet)."""
  length_px = 32 if scale == "graspnet" else 8
  return (
    AxisValue("iid", (f"test_depth_noise={SIGMA}",)),
    AxisValue("z2", ("noise.kind=z2", "noise.a=0.002", "noise.b=0.032")),
    AxisValue("correlated", ("noise.kind=correlated", f"test_depth_noise={SIGMA}",
                             f"noise.length_px={length_px}")),
    AxisValue("holes", ("noise.kind=holes", "noise.edge_range=0.03", "noise.edge_window=3",
                        "noise.edge_drop=0.8", "noise.dark_luminance=0.15", "noise.dark_drop=0.7")),
  )


# applied after the model's overrides: `clean` switches every model off (no noisy copy)
WHERE = (
  AxisValue("clean", ("test_depth_noise=0", "noise.sigma=0", "noise.a=0", "noise.b=0",
                      "noise.edge_drop=0", "noise.dark_drop=0")),
  AxisValue("network", ("noise_on=network",)),
  AxisValue("fas", ("noise_on=fas",)),
  AxisValue("both", ("noise_on=both",)),
)

METHODS = (
  AxisValue("AVN(RGB)+FAS", ("source=avn",) + common.train_set("modality", "rgb")),
  AxisValue("AVN(depth)+FAS", ("source=avn",) + common.train_set("modality", "depth")),
)


def trials(scale: str, seeds) -> tuple[Trial, ...]:
  """camera x method x model x where x seed, less AVN(RGB)'s redundant dumps (see the
  module docstring): labels as axes would give them, so tables average the seeds."""
  out = []
  for camera in common.camera_values("both"):
    for method in METHODS:
      rgb = method.label == "AVN(RGB)+FAS"
      for model in noise_models(scale):
        for where in WHERE:
          if rgb and where.label == "network" and model.label != "iid":
            continue                                 # the control, once per camera and seed
          where_set = ("noise_on=fas",) if rgb and where.label == "both" else where.overrides
          for seed in common.seed_axis(seeds).values:
            labels = (("camera", camera.label), ("method", method.label), ("model", model.label),
                      ("where", where.label), ("seed", seed.label))
            out.append(Trial("__".join(f"{k}={v}" for k, v in labels),
                             camera.overrides + method.overrides + model.overrides + where_set
                             + seed.overrides, labels))
  return tuple(out)


def get_config(scale: str = "small") -> StudyConfig:
  seeds = (0,) if scale == "tiny" else common.SEEDS
  return StudyConfig(
    name=f"noise_decomposition_{scale}",
    description="AP (mean over seen/similar/novel, percent) with test-depth noise on the "
    "network input only, on FAS only, or on both, for four noise models (iid, std growing "
    "with z^2, spatially correlated, holes at depth edges and dark surfaces), per camera; "
    "each camera's AVNs are trained on its clean frames. AVN(RGB) reads no depth: its "
    "network column is measured for iid only (a control: it must equal clean) and its both "
    "column is its fas trial (the same inputs).",
    base=common.base(scale),
    trials=trials(scale, seeds),
    tables=(
      TableSpec("AP (mean of splits): noise on the network input, on FAS, on both",
                rows=("camera", "method", "model"), cols=("where",), metrics=("AP",),
                splits=("mean",)),
      TableSpec("AP per split", rows=("camera", "method", "model", "where"), cols=("split",),
                metrics=("AP",)),
    ),
    paper="The paper adds Gaussian noise to the test depth at one level and compares "
    "RGBD-Grasp with Fang et al.'s point-cloud network (Table I). It neither separates the "
    "network's input from the grasp search nor uses structured noise; this study does.",
  )
