"""Ground-truth AVH rasteriser: jit kernel vs the loop oracle, crops, batching, rules."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_labels_loop import loop_avh_table

from graspjax import geometry as geo
from graspjax.avn import labels as L

H, W = 48, 64
GRID = (12, 16)
K = geo.intrinsics_matrix(60.0, 58.0, 31.7, 23.2)
BASE = L.LabelConfig(num_views=60, num_angles=6, grid=GRID, friction_threshold=0.8)


def random_rotation(rng, max_angle):
  axis = rng.normal(size=3)
  axis /= np.linalg.norm(axis)
  angle = rng.uniform(-max_angle, max_angle)
  k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
  return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def random_table(rng, m, k=K, image_hw=(H, W)) -> L.GraspTable:
  """Random grasps in the frame-0 camera, most of them inside its view."""
  h, w = image_hw
  z = rng.uniform(0.4, 1.0, m)
  u = rng.uniform(-4, w + 4, m)
  v = rng.uniform(-4, h + 4, m)
  point = np.asarray(geo.back_project(np.stack([u, v], -1), z, k))
  approach = rng.normal(size=(m, 3))
  approach /= np.linalg.norm(approach, axis=1, keepdims=True)
  r = rng.normal(size=(m, 3))
  closing = r - np.sum(r * approach, 1, keepdims=True) * approach
  closing /= np.linalg.norm(closing, axis=1, keepdims=True)
  friction = rng.choice([-1.0, 0.0, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2], m)
  return L.GraspTable(
    point=point.astype(np.float32), approach=approach.astype(np.float32),
    closing=closing.astype(np.float32), friction=friction.astype(np.float32),
    width=rng.uniform(0.01, 0.1, m).astype(np.float32), depth=np.full(m, 0.02, np.float32),
    object_index=rng.integers(0, 5, m).astype(np.int32), mask=rng.random(m) < 0.9,
  )


def random_pose(rng):
  pose = np.eye(4)
  pose[:3, :3] = random_rotation(rng, 0.15)
  pose[:3, 3] = rng.normal(scale=0.02, size=3)
  return pose.astype(np.float32)


def random_depth(rng, hw=(H, W)):
  """A wavy surface at 0.5..0.9 m with some invalid (0) pixels: hides part of the grasps."""
  h, w = hw
  yy, xx = np.mgrid[0:h, 0:w]
  d = 0.7 + 0.2 * np.sin(xx / 7.0 + rng.uniform(0, 6)) * np.cos(yy / 5.0)
  d[rng.random((h, w)) < 0.1] = 0.0
  return d.astype(np.float32)


@pytest.mark.parametrize("config", [
  BASE,
  dataclasses.replace(BASE, value="friction", visibility=False, friction_threshold=0.4),
], ids=["binary-visibility", "friction-novisibility"])
def test_jit_matches_loop_oracle_on_random_tables(config):
  rng = np.random.default_rng(0)
  for _ in range(3):
    table = random_table(rng, 600)
    pose = random_pose(rng)
    depth = random_depth(rng) if config.visibility else None
    ours = np.asarray(L.rasterize_avh(table, pose, K, (H, W), config, depth))
    ref = loop_avh_table(table, pose, K, (H, W), config, depth)
    assert ref.sum() > 20  # the test exercises real positives
    np.testing.assert_array_equal(ours, ref)


def test_single_grasp_lands_in_its_cell_and_class_and_filters_apply():
  config = dataclasses.replace(BASE, visibility=False)
  anchors = np.asarray(geo.class_rotations(config.num_views, config.num_angles))
  cls = 17
  centers = np.asarray(geo.cell_centers((H, W), GRID))
  gy, gx = 5, 9
  point = np.asarray(geo.back_project(centers[gy, gx], 0.6, K))
  m = 4
  table = L.pad_table(L.GraspTable(
    point=np.stack([point] * 3).astype(np.float32),
    # a valid grasp; the same approaching toward the camera; the same with mu above threshold
    approach=np.stack([anchors[cls][:, 0], -anchors[cls][:, 0], anchors[cls][:, 0]]).astype(np.float32),
    closing=np.stack([-anchors[cls][:, 1]] * 3).astype(np.float32),  # half turn: same class
    friction=np.asarray([0.3, 0.1, 0.9], np.float32), width=np.full(3, 0.05, np.float32),
    depth=np.full(3, 0.02, np.float32), object_index=np.zeros(3, np.int32), mask=np.ones(3, bool),
  ), m)
  avh = np.asarray(L.rasterize_avh(table, np.eye(4, dtype=np.float32), K, (H, W), config))
  assert avh.shape == (GRID[0], GRID[1], 360)
  assert avh.sum() == 1.0 and avh[gy, gx, cls] == 1.0
  graded = np.asarray(L.rasterize_avh(table, np.eye(4, dtype=np.float32), K, (H, W),
                                      dataclasses.replace(config, value="friction")))
  np.testing.assert_allclose(graded[gy, gx, cls], 0.8, rtol=1e-6)
  assert np.count_nonzero(graded) == 1


def test_visibility_drops_hidden_grasps_only_beyond_tolerance():
  config = BASE
  anchors = np.asarray(geo.class_rotations(60, 6))
  center = np.asarray(geo.cell_centers((H, W), GRID))[3, 4]
  zs = np.asarray([0.60, 0.615, 0.64], np.float32)  # observed 0.6, tolerance 0.02
  pts = np.stack([np.asarray(geo.back_project(center, z, K)) for z in zs]).astype(np.float32)
  classes = [0, 100, 200]
  table = L.GraspTable(
    point=pts, approach=anchors[classes][:, :, 0], closing=anchors[classes][:, :, 1],
    friction=np.full(3, 0.2, np.float32), width=np.full(3, 0.05, np.float32),
    depth=np.full(3, 0.02, np.float32), object_index=np.zeros(3, np.int32), mask=np.ones(3, bool))
  depth = np.full((H, W), 0.6, np.float32)
  avh = np.asarray(L.rasterize_avh(table, np.eye(4, dtype=np.float32), K, (H, W), config, depth))
  assert avh[3, 4, 0] == 1 and avh[3, 4, 100] == 1 and avh[3, 4, 200] == 0
  no_depth = np.zeros((H, W), np.float32)  # unknown depth keeps every grasp
  avh = np.asarray(L.rasterize_avh(table, np.eye(4, dtype=np.float32), K, (H, W), config, no_depth))
  assert avh[3, 4, 200] == 1
  with pytest.raises(ValueError, match="visibility"):
    L.rasterize_avh(table, np.eye(4, dtype=np.float32), K, (H, W), config)


def test_crop_and_resize_labels_equal_the_matching_block_of_the_full_image():
  """Cell-aligned crop (+ 2x resize): the cropped-K AVH is exactly a block of the full AVH."""
  rng = np.random.default_rng(1)
  config = dataclasses.replace(BASE, visibility=False)
  table = random_table(rng, 800)
  pose = random_pose(rng)
  full = np.asarray(L.rasterize_avh(table, pose, K, (H, W), config))
  # cells are 4 x 4 pixels: crop x0=8 (2 cells), y0=4 (1 cell), 32 x 24 pixels (8 x 6 cells),
  # resized 2x to 64 x 48 with an 8-pixel grid of 6 x 8 cells
  k_crop = geo.crop_resize_intrinsics(K, (8, 4, 32, 24), (64, 48))
  cropped = np.asarray(L.rasterize_avh(table, pose, k_crop, (H, W), dataclasses.replace(config, grid=(6, 8))))
  assert full[1:7, 2:10].sum() > 10
  np.testing.assert_array_equal(cropped, full[1:7, 2:10])


def test_random_crops_match_loop_oracle_with_cropped_K():
  rng = np.random.default_rng(2)
  config = BASE
  for _ in range(3):
    table = random_table(rng, 500)
    pose = random_pose(rng)
    big_depth = random_depth(rng, (96, 128))
    big_k = np.asarray(geo.resize_intrinsics(K, (W, H), (128, 96)))
    table = random_table(rng, 500, big_k, (96, 128))
    cw, ch = int(rng.integers(48, 128)), int(rng.integers(36, 96))
    x0, y0 = int(rng.integers(0, 128 - cw + 1)), int(rng.integers(0, 96 - ch + 1))
    k_net = np.asarray(geo.crop_resize_intrinsics(big_k, (x0, y0, cw, ch), (W, H)))
    import cv2

    depth = cv2.resize(big_depth[y0:y0 + ch, x0:x0 + cw], (W, H), interpolation=cv2.INTER_NEAREST)
    ours = np.asarray(L.rasterize_avh(table, pose, k_net, (H, W), config, depth))
    ref = loop_avh_table(table, pose, k_net, (H, W), config, depth)
    assert ref.sum() > 5
    np.testing.assert_array_equal(ours, ref)


def test_batch_vmap_avh_from_batch_and_numpy_twin():
  rng = np.random.default_rng(3)
  config = BASE
  tables = [random_table(rng, 600) for _ in range(2)]
  poses = np.stack([random_pose(rng) for _ in range(2)])
  depths = np.stack([random_depth(rng) for _ in range(2)])
  ks = np.stack([K, np.asarray(geo.crop_resize_intrinsics(K, (4, 2, 56, 42), (W, H)))])
  stacked = jax.tree.map(lambda *a: np.stack(a), *tables)
  batch = {"rgb": np.zeros((2, H, W, 3), np.uint8), "depth": depths, "K": ks, "camera_pose": poses,
           **stacked.to_batch()}
  avh = np.asarray(jax.jit(lambda b: L.avh_from_batch(b, config))(batch))
  for i in range(2):
    single = np.asarray(L.rasterize_avh(tables[i], poses[i], ks[i], (H, W), config, depths[i]))
    np.testing.assert_array_equal(avh[i], single)
    twin = L.rasterize_avh_numpy(tables[i], poses[i], ks[i], (H, W), config, depths[i])
    np.testing.assert_array_equal(twin, single)
  given = {"avh": jnp.ones((2,) + GRID + (360,))}
  assert L.avh_from_batch(given, config) is not None
  assert float(L.avh_from_batch(given, config).sum()) == 2 * 12 * 16 * 360
  with pytest.raises(ValueError, match="expected"):
    L.avh_from_batch({"avh": jnp.ones((2, 3, 3, 360))}, config)
  with pytest.raises(KeyError, match="table_"):
    L.avh_from_batch({"rgb": batch["rgb"]}, config)


def test_numpy_twin_friction_values():
  rng = np.random.default_rng(4)
  config = dataclasses.replace(BASE, value="friction", visibility=False, friction_threshold=0.4)
  table = random_table(rng, 600)
  pose = random_pose(rng)
  np.testing.assert_array_equal(
    L.rasterize_avh_numpy(table, pose, K, (H, W), config),
    np.asarray(L.rasterize_avh(table, pose, K, (H, W), config)))


def test_label_config_validation():
  with pytest.raises(ValueError, match="value"):
    L.LabelConfig(value="soft")
  with pytest.raises(ValueError, match="grid"):
    L.LabelConfig(grid=(0, 4))
  assert L.LabelConfig().num_classes == 360
