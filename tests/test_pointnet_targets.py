"""Training targets of the point-cloud network against a slow reference that follows the
GraspNet baseline literally (full (Ns, V, A, D) label blocks, then its loss's slicing)."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from graspjax import geometry
from graspjax.data.graspnet import GraspNetDataset
from graspjax.pointnet import model as model_lib
from graspjax.pointnet import ops
from graspjax.pointnet import targets as T
from graspjax.pointnet.trainer import crop_frames, target_scores

SA_POINTS = (256, 128, 64, 32)
NUM_POINTS = 1024


def reference_targets(points, seg, seeds, used, views, max_width=0.1):
  """The baseline's process_grasp_labels + compute_grasp_loss slicing, with loops.

  ``used``: list of (ObjectLabels, (keep, mu)). Returns dict of full-precision arrays:
  view_label (Ns, V), and per (Ns, V, D) the target angle, score and width that the loss
  would read at each view, the crop rotation per (Ns, V) and the grasp point per seed.
  """
  nv = len(views)
  merged_pts, merged_mu, merged_w, merged_rot = [], [], [], []
  for o, (keep, mu) in used:
    r = o.pose[:3, :3].astype(np.float64)
    moved = views @ r.T
    view_inds = np.zeros(nv, int)
    for j in range(nv):  # knn(ref=moved views, query=template view j)
      view_inds[j] = int(np.argmin(((moved - views[j]) ** 2).sum(1)))
    base = np.asarray(geometry.viewpoint_to_matrix(jnp.asarray(-views, jnp.float32), jnp.zeros(nv)))
    rot_trans = np.einsum("ij,vjk->vik", r, base)[view_inds]
    for q, p in enumerate(keep):
      merged_pts.append(o.points[p] @ r.T + o.pose[:3, 3])
      merged_mu.append(mu[q][view_inds])
      merged_w.append(np.asarray(o.offsets[p], np.float32)[view_inds][..., 2])
      merged_rot.append(rot_trans)
  merged_pts = np.asarray(merged_pts)
  ns = len(seeds)
  nn = np.zeros(ns, int)
  for s in range(ns):
    nn[s] = int(np.argmin(((merged_pts - points[seeds[s]]) ** 2).sum(1)))
  labels = np.stack([merged_mu[g] for g in nn]).astype(np.float64)  # (Ns, V, A, D)
  widths = np.stack([merged_w[g] for g in nn])
  u_max = labels.max()
  mask = (labels > 0) & (widths <= max_width)
  score = np.zeros_like(labels)
  score[mask] = np.log(u_max / labels[mask])
  view_label = score.reshape(ns, nv, -1).max(-1)
  angle = np.argmax(score, axis=2)  # (Ns, V, D): torch argmax, first maximum
  t_score = np.take_along_axis(score, angle[:, :, None], 2)[:, :, 0]
  t_width = np.take_along_axis(widths, angle[:, :, None], 2)[:, :, 0]
  return dict(view_label=view_label, angle=angle, score=t_score, width=t_width, u_max=u_max,
              rot=np.stack([merged_rot[g] for g in nn]), grasp_point=merged_pts[nn],
              objectness=(seg[seeds] > 0).astype(int))


@pytest.fixture(scope="module")
def frame(tiny_dataset):
  ds = GraspNetDataset(tiny_dataset, "kinect")
  cfg = T.TargetConfig(min_object_points=3, min_grasp_points=6)
  views = model_lib.template_views(300)
  scene, fr = 0, 5
  rng = np.random.default_rng(0)
  depth, seg = ds.depth(scene, fr), ds.label(scene, fr)
  cloud = T.depth_cloud(depth, ds.meta(scene, fr)["intrinsic_matrix"])
  flat = T.valid_points(cloud)
  pick = flat[T.sample_indices(flat.shape[0], NUM_POINTS, rng)]
  points, seg_s = cloud.reshape(-1, 3)[pick], seg.reshape(-1)[pick]
  objects = T.load_objects(ds, scene, fr)
  selections = [T.select_grasp_points(o, points, seg_s, cfg, rng) for o in objects]
  levels = T.fps_levels(points, SA_POINTS)
  seeds = T.seed_indices(levels)
  return dict(ds=ds, cfg=cfg, views=views, points=points, seg=seg_s, objects=objects,
              selections=selections, levels=levels, seeds=seeds)


def test_targets_match_slow_reference(frame):
  f = frame
  used = [(o, s) for o, s in zip(f["objects"], f["selections"]) if s is not None]
  assert len(used) >= 1, "fixture frame should have labelled objects"
  got = T.frame_targets(f["points"], f["seg"], f["seeds"], f["objects"], f["selections"],
                        f["views"], f["cfg"])
  ref = reference_targets(f["points"], f["seg"], f["seeds"], used, f["views"])
  np.testing.assert_array_equal(got["objectness"], ref["objectness"])
  np.testing.assert_allclose(got["grasp_point"], ref["grasp_point"], atol=1e-6)
  assert got["mu_max"] == pytest.approx(ref["u_max"], rel=1e-3)
  score = np.asarray(target_scores(jnp.asarray(got["mu"].astype(np.float32)), got["mu_max"]))
  np.testing.assert_allclose(score.max(-1), ref["view_label"], atol=2e-3)
  counted = ref["score"] > 0.1  # what the loss reads (below THRESH_BAD it is masked)
  assert counted.sum() > 50
  np.testing.assert_array_equal(got["angle"][counted], ref["angle"][counted])
  np.testing.assert_allclose(score[counted], ref["score"][counted], atol=2e-3)
  np.testing.assert_allclose(got["width"][counted].astype(np.float32), ref["width"][counted],
                             atol=1e-4)
  # crop rotations at every view, through the device-side gather
  batch = {k: jnp.asarray(got[k])[None] for k in ("view_map", "grasp_object", "object_rotation")}
  for v in (0, 17, 150, 299):
    top = jnp.full((1, len(f["seeds"])), v, jnp.int32)
    rot = np.asarray(crop_frames(batch, top, 300))[0]
    np.testing.assert_allclose(rot, ref["rot"][:, v], atol=1e-5)


def test_seed_levels_match_jax_fps(frame):
  pts = jnp.asarray(frame["points"])
  lev1 = np.asarray(ops.farthest_point_sample(pts, SA_POINTS[0]))
  np.testing.assert_array_equal(lev1, frame["levels"][0])
  lev2 = np.asarray(ops.farthest_point_sample(pts[lev1], SA_POINTS[1]))
  np.testing.assert_array_equal(lev1[lev2], frame["seeds"])


def test_visibility_and_subset(frame):
  f = frame
  cfg = dataclasses.replace(f["cfg"], grasp_point_fraction=1.0, min_grasp_points=0)
  for o in f["objects"]:
    sel = T.select_grasp_points(o, f["points"], f["seg"], cfg, np.random.default_rng(1))
    own = f["points"][f["seg"] == o.obj_id + 1]
    if len(own) < cfg.min_object_points:
      assert sel is None
      continue
    cam = o.points @ o.pose[:3, :3].T + o.pose[:3, 3]
    visible = [i for i in range(len(cam)) if np.sqrt(((own - cam[i]) ** 2).sum(1)).min() < 0.01]
    if sel is None:
      assert not visible
      continue
    keep, mu = sel
    assert sorted(keep.tolist()) == visible
    coll = np.asarray(o.collision)[keep]
    assert np.all(mu[coll] == 0)
    np.testing.assert_array_equal(mu[~coll], np.asarray(o.scores)[keep][~coll])


def test_make_record_shapes_and_augmentation(frame):
  ds = frame["ds"]
  cfg = dataclasses.replace(frame["cfg"], augment=True)
  rng = np.random.default_rng(4)
  rec = T.make_record(ds, 0, 5, SA_POINTS, NUM_POINTS, cfg, rng, frame["views"])
  ns = SA_POINTS[1]
  assert rec["points"].shape == (NUM_POINTS, 3)
  assert rec["mu"].shape == (ns, 300, 4) and rec["angle"].dtype == np.uint8
  assert [rec[f"fps{i}"].shape[0] for i in range(1, 5)] == list(SA_POINTS)
  assert rec["object_rotation"].shape == (cfg.max_objects, 3, 3)
  # augmentation is an isometry of the cloud: the rotated object frames stay orthogonal
  r = rec["object_rotation"]
  np.testing.assert_allclose(np.einsum("oji,ojk->oik", r, r), np.broadcast_to(np.eye(3), r.shape),
                             atol=1e-5)


def test_workspace_mask_box():
  cloud = np.array([[[0, 0, 0.5], [0.05, 0, 0.5], [0.5, 0, 0.5]]], np.float32)
  seg = np.array([[1, 0, 0]])
  m = T.workspace_mask(cloud, seg, np.eye(4), outlier=0.02)
  assert m.tolist() == [[True, False, False]]
  m = T.workspace_mask(cloud, seg, np.eye(4), outlier=0.06)
  assert m.tolist() == [[True, True, False]]


def test_best_angle_rule():
  mu = np.zeros((3, 2), np.float32)
  w = np.full((3, 2), 0.05, np.float32)
  mu[:, 0] = [0.4, 0.2, 0.2]  # depth 0: tie between angles 1 and 2 -> angle 1
  w[1, 0] = 0.04
  mu[:, 1] = [0.2, 0.0, 0.0]
  w[0, 1] = 0.12  # the only mu of depth 1 is too wide: no valid angle
  m, a, wb = T.best_angle(mu, w, 0.1)
  assert a.tolist() == [1, 0] and m.tolist() == pytest.approx([0.2, 0.0])
  assert wb[0] == pytest.approx(0.04)
