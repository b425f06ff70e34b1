"""Tests for graspjax.viz.grippers: metric gripper boxes, image lines, meshes, GLB."""

import numpy as np
import pytest

from graspjax.geometry import intrinsics_matrix
from graspjax.viz import grippers


def _random_rotation(rng):
  q, r = np.linalg.qr(rng.normal(size=(3, 3)))
  q = q * np.sign(np.diag(r))
  if np.linalg.det(q) < 0:
    q[:, 0] *= -1
  return q


def _metric_masks(target, w, d, height=0.02, finger_width=0.01, depth_base=0.02):
  """graspnetAPI eval_utils.collision_detection masks, copied verbatim (one grasp)."""
  mask1 = (target[:, 2] > -height / 2) & (target[:, 2] < height / 2)
  mask2 = (target[:, 0] > -depth_base) & (target[:, 0] < d)
  mask3 = target[:, 1] > -(w / 2 + finger_width)
  mask4 = target[:, 1] < -w / 2
  mask5 = target[:, 1] < (w / 2 + finger_width)
  mask6 = target[:, 1] > w / 2
  mask7 = (target[:, 0] > -(depth_base + finger_width)) & (target[:, 0] < -depth_base)
  left = mask1 & mask2 & mask3 & mask4
  right = mask1 & mask2 & mask5 & mask6
  bottom = mask1 & mask3 & mask5 & mask7
  return left, right, bottom


def test_gripper_boxes_match_metric_masks():
  rng = np.random.default_rng(0)
  pts = rng.uniform(-0.08, 0.08, size=(20000, 3))
  for w, d in [(0.03, 0.02), (0.08, 0.04), (0.01, 0.01)]:
    boxes = grippers.gripper_boxes(w, d)[0]
    inside = [np.all((pts > b[0]) & (pts < b[1]), axis=1) for b in boxes]
    for ours, theirs in zip(inside, _metric_masks(pts, w, d)):
      assert ours.sum() > 0
      np.testing.assert_array_equal(ours, theirs)


def test_gripper_mesh_is_the_boxes_in_camera_frame():
  rng = np.random.default_rng(1)
  rot = np.stack([_random_rotation(rng) for _ in range(3)])
  t = rng.normal(size=(3, 3)) * 0.1 + [0, 0, 0.5]
  w = np.array([0.02, 0.05, 0.1])
  d = np.array([0.01, 0.02, 0.03])
  mesh = grippers.gripper_mesh(rot, t, w, d, scores=[0.1, 0.5, 0.9])
  assert len(mesh.faces) == 3 * 3 * 12
  boxes = grippers.gripper_boxes(w, d)
  vol = np.prod(boxes[:, :, 1] - boxes[:, :, 0], axis=-1).sum()
  assert mesh.volume == pytest.approx(vol, rel=1e-9)
  # every vertex, mapped back into its gripper's frame, sits on its box's corners
  v = np.asarray(mesh.vertices).reshape(3, 3, 8, 3)
  local = np.einsum("nji,nbkj->nbki", rot, v - t[:, None, None])
  np.testing.assert_allclose(local.min(2), boxes[:, :, 0], atol=1e-12)
  np.testing.assert_allclose(local.max(2), boxes[:, :, 1], atol=1e-12)


def test_gripper_lines_project_fingertips():
  K = intrinsics_matrix(500.0, 500.0, 320.0, 240.0)
  rot = np.eye(3)[None]  # approach = +x camera, closing = +y
  t = np.array([[0.0, 0.0, 0.5]])
  lines, visible = grippers.gripper_lines(K=K, rotation=rot, translation=t, width=[0.04],
                                          depth=[0.02])
  assert visible.all()
  # right fingertip: camera point (0.02, 0.02, 0.5)
  np.testing.assert_allclose(lines[0, 1, 1], [320 + 500 * 0.04, 240 + 500 * 0.04], atol=1e-9)
  arr = np.zeros((1, 17))
  arr[0, 1], arr[0, 3] = 0.04, 0.02
  arr[0, 4:13] = rot.reshape(9)
  arr[0, 13:16] = t
  lines2, _ = grippers.gripper_lines(arr, K)
  np.testing.assert_allclose(lines, lines2)


def test_draw_grasps_changes_pixels_along_the_fingers():
  K = intrinsics_matrix(500.0, 500.0, 80.0, 60.0)
  img = np.zeros((120, 160, 3), np.uint8)
  rot = np.eye(3)[None]
  t = np.array([[0.0, 0.0, 0.5]])
  out = grippers.draw_grasps(img, rot, t, [0.04], [0.02], K, color=(0, 255, 0))
  assert out.shape == img.shape and out.dtype == np.uint8
  assert img.max() == 0  # input untouched
  # the right finger runs from u=60..100 at v=80; its middle pixel is green
  assert out[80, 80, 1] > 200 and out[80, 80, 0] == 0
  assert out[5, 5].max() == 0
  with pytest.raises(ValueError, match="uint8"):
    grippers.draw_grasps(img.astype(np.float32), rot, t, [0.04], [0.02], K)
  scored = grippers.draw_grasps(img, np.repeat(rot, 2, 0), np.repeat(t, 2, 0), [0.04, 0.06],
                                [0.02, 0.02], K, scores=[0.2, 0.9])
  assert scored.sum() > 0


def test_scene_glb_round_trip(tmp_path):
  import trimesh

  rng = np.random.default_rng(2)
  pts = rng.uniform(-0.2, 0.2, size=(500, 3)) + [0, 0, 0.6]
  cols = rng.integers(0, 255, size=(500, 3)).astype(np.uint8)
  arr = np.zeros((4, 17))
  arr[:, 0] = [0.1, 0.4, 0.7, 1.0]
  arr[:, 1], arr[:, 2], arr[:, 3] = 0.05, 0.02, 0.02
  arr[:, 4:13] = np.eye(3).reshape(9)
  arr[:, 13:16] = pts[:4]
  path = grippers.scene_glb(tmp_path / "s.glb", pts, cols, arr)
  assert path.exists() and not list(tmp_path.glob(".*tmp"))
  scene = trimesh.load(path)
  geoms = list(scene.geometry.values())
  assert any(isinstance(g, trimesh.PointCloud) and len(g.vertices) == 500 for g in geoms)
  assert any(isinstance(g, trimesh.Trimesh) and len(g.faces) == 4 * 36 for g in geoms)


def _row(score, t, width=0.04):
  row = np.zeros(17)
  row[0], row[1], row[2], row[3] = score, width, 0.02, 0.02
  row[4:13] = np.eye(3).reshape(9)
  row[13:16] = t
  return row


def test_upscale_frame_keeps_projections_on_the_same_pixel_centres():
  K = intrinsics_matrix(200.0, 210.0, 159.5, 89.5)
  img = np.zeros((180, 320, 3), np.uint8)
  big, K_big, factor = grippers.upscale_frame(img, K, 960)
  assert factor == 3 and big.shape == (540, 960, 3)
  p = np.array([0.03, -0.02, 0.6])
  u, v = (K @ p)[:2] / p[2]
  ub, vb = (K_big @ p)[:2] / p[2]
  np.testing.assert_allclose([ub, vb], [3 * (u + 0.5) - 0.5, 3 * (v + 0.5) - 0.5], atol=1e-9)
  same, K_same, one = grippers.upscale_frame(np.zeros((90, 1000, 3), np.uint8), K, 960)
  assert one == 1 and same.shape == (90, 1000, 3)
  np.testing.assert_array_equal(K_same, K)


def test_picture_score_range_spans_the_drawn_scores():
  assert grippers.picture_score_range([0.2, 0.5, 0.3]) == (0.2, 0.5)
  assert grippers.picture_score_range([0.7, 0.7]) == (0.0, 1.0)
  assert grippers.picture_score_range([3.0, 3.0]) == (2.0, 3.0)
  assert grippers.picture_score_range([-1.0, 4.0]) == (-1.0, 4.0)


def test_grasp_picture_draws_the_top_grasps_a_colour_bar_and_a_legend():
  K = intrinsics_matrix(200.0, 200.0, 159.5, 89.5)
  img = np.full((180, 320, 3), 128, np.uint8)
  # three grippers left, middle and right of the frame; scores 0.2 < 0.6 < 0.9
  g = np.stack([_row(0.2, [-0.25, 0.0, 0.6]), _row(0.9, [0.0, 0.0, 0.6]), _row(0.6, [0.25, 0.0, 0.6])])
  pic = grippers.grasp_picture(img, g, K, top=2)
  assert pic.dtype == np.uint8 and pic.shape[1] >= 960 + 100 and pic.shape[0] > 540
  frame = pic[:540, :960].astype(int)
  changed = np.abs(frame - 128).sum(-1) > 0
  cols = np.flatnonzero(changed.any(0))
  # the two best grippers are drawn (middle and right), the worst (left, u ~ 1/4 * 960 - 250) is not
  u_left = 3 * (K[0, 0] * -0.25 / 0.6 + 159.5 + 0.5) - 0.5
  assert not changed[:, : int(u_left) + 40].any()
  assert cols.min() > u_left + 40 and cols.max() > 600
  # the best (0.9, middle) is red, the second (0.6, the bar's low end) blue
  mid = frame[:, 420:540][changed[:, 420:540]]
  right = frame[:, 660:][changed[:, 660:]]
  assert (mid[:, 0] > mid[:, 2] + 80).sum() > 20 and (right[:, 2] > right[:, 0] + 80).sum() > 20
  # a colour bar to the right of the frame: red at its top, blue at its bottom
  bar = pic[:540, 960:]
  reddish = (bar[..., 0].astype(int) - bar[..., 2] > 100).any(1)
  bluish = (bar[..., 2].astype(int) - bar[..., 0] > 100).any(1)
  assert np.flatnonzero(reddish).min() < np.flatnonzero(bluish).min()
  # the legend strip under the frame holds text
  assert (pic[545:].min(-1) < 128).sum() > 200
  # drawing none leaves the frame as the upscaled image
  none = grippers.grasp_picture(img, g, K, top=0)
  assert np.all(none[:540, :960] == 128)
  empty = grippers.grasp_picture(img, np.zeros((0, 17)), K)
  assert empty.shape == none.shape
  with pytest.raises(ValueError, match="top"):
    grippers.grasp_picture(img, g, K, top=-1)
