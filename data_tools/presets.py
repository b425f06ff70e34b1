"""Dataset presets for ``graspjax make-dataset`` and the config they resolve to.

A :class:`DatasetConfig` says everything that decides the files: the object
catalogue sizes, the scene ids per official split, the image size, and the configs of
the scene layout, renderer, sensors and collision labels. Presets:

* ``test``: the pytest fixture's dataset: 3 train objects, 2 scenes (train 0 and
  test_seen 100), 160x90 images, 16 grasp points per object.
* ``tiny``: tests and the demo: one train scene, one validation scene and one scene per
  test split, 320x180 images, 8 objects (4 train, 2 similar, 2 novel) with 32 grasp points.
* ``small``: CPU experiments, GraspNet-like layouts (:data:`SMALL_SCENE`: 6-10 objects
  per scene spread towards the frame's edges): 16 train scenes (4,096 training images per
  camera), 4 validation scenes and 4 scenes per test split, 32 objects (16 train, 8 similar, 8 novel) with 128 grasp points, 320x180 images
  (generation cost in docs/benchmark.md).
* ``small_v1``: ``small`` as it was first defined (3-6 objects within 0.14 m of the
  table centre, 2 scenes per test split, ~37 min on 2 cores); earlier results name it.
* ``standard``: accelerator studies: the full 190 scenes (90 train, 10 validation, 90 test)
  and 88 objects, 640x360.

Every preset keeps 256 frames per scene per camera (graspnetAPI hard-codes 256).
Measured wall times and sizes are in docs/benchmark.md. Any field can be
overridden with dotted ``key=value`` strings (:func:`graspjax.config.apply_overrides`).
"""

from __future__ import annotations

import dataclasses

from data_tools.collision_labels import CollisionLabelConfig
from data_tools.grasp_labels import GraspLabelConfig
from data_tools.render import RenderConfig
from data_tools.scenes import SceneConfig
from data_tools.sensors import SensorConfig
from graspjax.label_grid import SPLITS

_SPLITS = ("train", "val", "test_seen", "test_similar", "test_novel")
"""The splits a dataset fills; field ``<split>_scenes`` of :class:`DatasetConfig` counts each."""


@dataclasses.dataclass(frozen=True)
class DatasetConfig:
  """What ``make-dataset`` writes.

  Attributes:
    name: preset name (recorded in ``dataset.json``).
    num_train_objects / num_similar_objects / num_novel_objects: catalogue sizes
      (``data_tools.objects.object_catalog``): train objects appear in train and
      test_seen scenes, similar ones in test_similar, novel ones in test_novel.
    train_scenes / val_scenes / test_seen_scenes / test_similar_scenes /
      test_novel_scenes: how many scenes of each split; ids start at 0 / 90 / 100 / 130 /
      160 (:data:`graspjax.label_grid.SPLITS`). Validation scenes are new layouts of the
      train objects.
    image_wh: (W, H) of every image (16:9; intrinsics scaled from 1280x720).
    cameras: which sensors to render.
    grasp_points: target number of grasp points per object for the grasp labels.
    labels: grasp-label config (``data_tools.grasp_labels``).
    scene / render / sensors / collision: component configs.
  """

  name: str = "tiny"
  num_train_objects: int = 6
  num_similar_objects: int = 2
  num_novel_objects: int = 2
  train_scenes: int = 1
  val_scenes: int = 0
  test_seen_scenes: int = 1
  test_similar_scenes: int = 1
  test_novel_scenes: int = 1
  image_wh: tuple[int, int] = (320, 180)
  cameras: tuple[str, ...] = ("kinect", "realsense")
  grasp_points: int = 64
  labels: GraspLabelConfig = GraspLabelConfig()
  scene: SceneConfig = SceneConfig()
  render: RenderConfig = RenderConfig()
  sensors: SensorConfig = SensorConfig()
  collision: CollisionLabelConfig = CollisionLabelConfig()

  def scene_ids(self) -> list[int]:
    """Scene ids in official numbering, split by split."""
    return [i for name in _SPLITS for i in SPLITS[name][: getattr(self, f"{name}_scenes")]]

  def validate(self) -> "DatasetConfig":
    """Raise ValueError naming the field when the config cannot make a dataset."""
    for name in _SPLITS:
      f, hi = f"{name}_scenes", len(SPLITS[name])
      v = getattr(self, f)
      if not 0 <= v <= hi:
        raise ValueError(f"DatasetConfig.{f}: expected 0..{hi} (official split size), got {v}")
    w, h = self.image_wh
    if w * 9 != h * 16 or w < 16:
      raise ValueError(f"DatasetConfig.image_wh: expected a 16:9 size such as (320, 180), got {self.image_wh}")
    for c in self.cameras:
      if c not in ("kinect", "realsense"):
        raise ValueError(f"DatasetConfig.cameras: expected 'kinect' and/or 'realsense', got {c!r}")
    if (self.train_scenes or self.val_scenes or self.test_seen_scenes) and self.num_train_objects < 1:
      raise ValueError("DatasetConfig.num_train_objects: train/val/test_seen scenes need >= 1 train "
                       "object")
    if self.test_similar_scenes and self.num_similar_objects < 1:
      raise ValueError("DatasetConfig.num_similar_objects: test_similar scenes need >= 1 object")
    if self.test_novel_scenes and self.num_novel_objects < 1:
      raise ValueError("DatasetConfig.num_novel_objects: test_novel scenes need >= 1 object")
    if self.scene.num_frames != 256:
      raise ValueError(f"DatasetConfig.scene.num_frames: graspnetAPI needs 256, got {self.scene.num_frames}")
    return self


SMALL_SCENE = SceneConfig(num_objects=(6, 10), region_radius=0.15, region_aspect=2.0,
                          cap_azimuth_deg=(-120.0, -60.0))
"""`small`'s layout, GraspNet-like: 6-10 objects on an ellipse of semi-axes 0.30 m (table x,
the image's horizontal axis) x 0.15 m, seen from a cap of azimuths -120..-60 degrees, so
objects reach the realsense frame's left and right edges. Measured on the generated test
scenes (every 16th frame): 3.9% of the realsense object centres lie inside the frame but
outside the old 4:3 centre crop and 6.3% outside the frame (objects cut by its edge), where
``tiny``'s 0.14 m disc gives 0% and 0%; the wide kinect frame keeps its objects inside the
crop (0.1%)."""


PRESETS: dict[str, DatasetConfig] = {
  "test": DatasetConfig(
    name="test",
    num_train_objects=3,
    num_similar_objects=0,
    num_novel_objects=0,
    train_scenes=1,
    test_seen_scenes=1,
    test_similar_scenes=0,
    test_novel_scenes=0,
    image_wh=(160, 90),
    grasp_points=16,
    scene=SceneConfig(num_objects=(2, 3)),
  ),
  "tiny": DatasetConfig(
    name="tiny",
    num_train_objects=4,
    num_similar_objects=2,
    num_novel_objects=2,
    val_scenes=1,
    grasp_points=32,
    scene=SceneConfig(num_objects=(1, 3)),
  ),
  "small_v1": DatasetConfig(  # the first `small`: kept so its results can be rerun
    name="small_v1",
    num_train_objects=16,
    num_similar_objects=4,
    num_novel_objects=4,
    train_scenes=16,
    test_seen_scenes=2,
    test_similar_scenes=2,
    test_novel_scenes=2,
    image_wh=(320, 180),
    grasp_points=128,
  ),
  "small": DatasetConfig(
    name="small",
    num_train_objects=16,
    num_similar_objects=8,  # 6-10 objects per scene need pools of 8+ (a scene caps at its pool)
    num_novel_objects=8,
    train_scenes=16,
    val_scenes=4,
    test_seen_scenes=4,
    test_similar_scenes=4,
    test_novel_scenes=4,
    image_wh=(320, 180),
    grasp_points=128,
    scene=SMALL_SCENE,
  ),
  "standard": DatasetConfig(
    name="standard",
    num_train_objects=60,
    num_similar_objects=14,
    num_novel_objects=14,
    train_scenes=90,
    val_scenes=10,
    test_seen_scenes=30,
    test_similar_scenes=30,
    test_novel_scenes=30,
    image_wh=(640, 360),
    grasp_points=256,
    scene=SceneConfig(num_objects=(6, 10), region_radius=0.18),
  ),
}


def get_preset(name: str) -> DatasetConfig:
  """The preset ``name``; ValueError listing the presets when it does not exist."""
  if name not in PRESETS:
    raise ValueError(f"unknown dataset preset {name!r}; expected one of {sorted(PRESETS)}")
  return PRESETS[name]
