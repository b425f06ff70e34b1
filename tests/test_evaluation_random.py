"""The evaluator against graspnetAPI, image by image, on randomised scenes.

tests/random_fixture.py draws scenes in the official layout (boxes, cylinders, spheres,
capsules and convex meshes of random sizes and poses, random camera trajectories, grasps
near the collision, emptiness and friction boundaries, tied scores); graspnetAPI scores
them in its own environment. Every image must come out identical: the same selected
grasps, the same collision / emptiness verdicts, the same mu per grasp and the same P@k.
The large run is experiments/checks/evaluator_agreement.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import random_fixture as rf


def test_random_scenes_vary_and_are_deterministic():
  kinds, counts = set(), set()
  for seed in range(12):
    sc = rf.draw_scene(seed)
    kinds |= {s.kind for s in sc.shapes}
    counts.add(len(sc.shapes))
    moved = np.abs(np.diff(sc.camera_wrt_table, axis=0)).max(axis=(1, 2))
    assert moved.min() > 1e-4  # every frame has its own camera pose
    lowest = []
    for shape, pose in zip(sc.shapes, sc.object_in_table):
      mesh, sdf = rf.build(shape)
      v = np.asarray(mesh.vertices)
      lowest.append((v @ pose[:3, :3].T + pose[:3, 3])[:, 2].min())
      # the SDF is negative inside, zero on the surface
      assert np.abs(sdf(v)).max() < 1e-6
      assert sdf(np.zeros((1, 3)) + v.mean(axis=0))[0] < 0
    assert -0.0021 < min(lowest) and max(lowest) < 0.0031  # on the table top
  assert kinds == set(rf.KINDS) and counts == {2, 3, 4}
  a, b = rf.random_dumps(rf.draw_scene(3), frames=[5]), rf.random_dumps(rf.draw_scene(3), frames=[5])
  np.testing.assert_array_equal(a[5], b[5])


def test_random_grasps_sit_on_the_boundaries():
  sc = rf.draw_scene(1)
  rot, _, width, depth, score, obj = rf.random_grasps(sc)
  assert np.allclose(np.einsum("nji,njk->nik", rot, rot), np.eye(3), atol=1e-9)
  assert (width >= 0).all() and (width > 0.1).any()  # some clipped by the metric
  assert len(np.unique(score)) < len(score)  # ties
  assert set(np.unique(depth)) >= {0.0, 0.01, 0.04}
  assert set(np.unique(obj)) == set(range(len(sc.shapes)))


@pytest.mark.oracle
def test_random_scene_matches_graspnetapi_on_a_few_frames(oracle, tmp_path):
  r = rf.compare_fixture(tmp_path, seed=7, oracle=oracle, frames=[0, 85, 170, 255])
  assert r["images"] == 4
  assert r["identical"] == 4, r["differ"]
  assert r["ap_ours"] == pytest.approx(r["ap_official"], abs=1e-9)
  assert r["ap_official"] > 0  # some grasps pass force closure


@pytest.mark.oracle
@pytest.mark.slow
def test_random_scenes_match_graspnetapi_eval_scene(oracle, tmp_path):
  """graspnetAPI's own eval_scene on 2 randomised scenes x 256 images (many minutes)."""
  for seed in (100, 101):
    r = rf.compare_fixture(tmp_path / str(seed), seed=seed, oracle=oracle)
    assert r["images"] == 256
    assert r["identical"] == 256, (seed, r["differ"][:10])
    assert r["ap_ours"] == pytest.approx(r["ap_official"], abs=1e-9)
