"""Models the simulator reads (graspjax.sim.shapes): a point-only ``nontextured.ply`` falls
back to the ``textured.obj`` beside it, and convex decompositions are cached on disk keyed by
the mesh file's content."""

from __future__ import annotations

import numpy as np
import pytest

from graspjax.sim import shapes

BOX = (0.04, 0.05, 0.06)


def _write_point_only_ply(path, points) -> None:
  """A PLY with a vertex element and no faces (what graspnetAPI reads as a point cloud)."""
  import trimesh

  trimesh.PointCloud(np.asarray(points, np.float64)).export(path)


def _model_dir(tmp_path, name="000", extents=BOX, with_obj=True):
  import trimesh

  d = tmp_path / name
  d.mkdir(parents=True)
  mesh = trimesh.creation.box(extents=extents)
  # points only, denser than the mesh's 8 corners (as the official files are)
  _write_point_only_ply(d / "nontextured.ply", mesh.sample(500, seed=0))
  if with_obj:
    mesh.export(d / "textured.obj")
  return d, mesh


def test_point_only_ply_falls_back_to_the_textured_obj(tmp_path):
  d, mesh = _model_dir(tmp_path)
  loaded, source = shapes.load_mesh(d / "nontextured.ply")
  assert source == d / "textured.obj"
  assert len(loaded.faces) == 12
  hull = shapes.model_pieces(d / "nontextured.ply", "hull")
  assert len(hull) == 1
  np.testing.assert_allclose(np.sort(np.abs(hull[0].vertices), axis=0),
                             np.tile(np.asarray(BOX) / 2, (8, 1)), atol=1e-9)
  # the simulator's mass properties come from the mesh: a solid box at the density
  from graspjax.sim import scene as scene_lib

  cfg = scene_lib.SimConfig(shapes="hull", density=1000.0)
  info = scene_lib.object_model_info(d / "nontextured.ply", cfg)
  assert info.mass == pytest.approx(1000.0 * np.prod(BOX), rel=1e-6)


def test_point_only_ply_without_an_obj_names_the_file_it_needs(tmp_path):
  d, _ = _model_dir(tmp_path, with_obj=False)
  with pytest.raises(shapes.ShapeError) as e:
    shapes.model_pieces(d / "nontextured.ply", "hull")
  message = str(e.value)
  assert "500 points and no faces" in message
  assert f"expected {d / 'textured.obj'} beside it" in message
  assert "\n" not in message


def test_a_mesh_ply_is_read_as_it_is(tmp_path):
  import trimesh

  d = tmp_path / "m"
  d.mkdir()
  trimesh.creation.box(extents=BOX).export(d / "nontextured.ply")
  _, source = shapes.load_mesh(d / "nontextured.ply")
  assert source == d / "nontextured.ply"  # no obj needed (and none there)


class SplitDecomposer:
  """A stand-in for CoACD: splits the mesh's vertices at the plane ``x = 0`` into two
  convex parts (each keeps the plane's section, so the union is the box), counting calls."""

  def __init__(self):
    self.calls = 0

  def __call__(self, vertices, faces, threshold, seed):
    self.calls += 1
    v = np.asarray(vertices, np.float64)
    section = v.copy()
    section[:, 0] = 0.0
    return [np.concatenate([v[v[:, 0] <= 0], section]), np.concatenate([v[v[:, 0] >= 0], section])]


def _mesh_ply(path, extents):
  import trimesh

  path.parent.mkdir(parents=True, exist_ok=True)
  trimesh.creation.box(extents=extents).export(path)


def test_decompositions_are_cached_on_disk_by_the_files_digest(tmp_path, monkeypatch):
  monkeypatch.setattr(shapes, "_COACD_CACHE", {})
  ply = tmp_path / "models" / "000" / "nontextured.ply"
  _mesh_ply(ply, BOX)
  cache = tmp_path / "cache"
  dec = SplitDecomposer()
  first = shapes.model_pieces(ply, "coacd", cache_dir=cache, decomposer=dec)
  assert dec.calls == 1 and len(first) == 2
  path = shapes.decomposition_path(cache, shapes.file_digest(ply), 0.05, 0)
  assert path.is_file()
  assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temp file left behind
  # the pieces are the decomposition: together they hold the box, each half of it
  inside = np.array([[-0.015, 0.0, 0.0], [0.015, 0.0, 0.0]])
  assert shapes.contains(first, inside).all()
  assert shapes.contains(first[:1], inside).tolist() == [True, False]

  # a new process (empty memory cache) reads the file: the decomposer is not called
  monkeypatch.setattr(shapes, "_COACD_CACHE", {})
  second = shapes.model_pieces(ply, "coacd", cache_dir=cache, decomposer=dec)
  assert dec.calls == 1
  assert len(second) == len(first)
  for a, b in zip(first, second):
    np.testing.assert_array_equal(a.vertices, b.vertices)

  # the same bytes elsewhere hit the same entry
  monkeypatch.setattr(shapes, "_COACD_CACHE", {})
  copy = tmp_path / "other" / "nontextured.ply"
  copy.parent.mkdir()
  copy.write_bytes(ply.read_bytes())
  shapes.model_pieces(copy, "coacd", cache_dir=cache, decomposer=dec)
  assert dec.calls == 1

  # an edited file misses it, and is decomposed and cached anew
  _mesh_ply(ply, (0.08, 0.05, 0.06))
  changed = shapes.model_pieces(ply, "coacd", cache_dir=cache, decomposer=dec)
  assert dec.calls == 2
  assert shapes.contains(changed, [[0.035, 0.0, 0.0]]).all()  # the wider box's pieces
  assert not shapes.contains(first, [[0.035, 0.0, 0.0]]).any()
  assert shapes.decomposition_path(cache, shapes.file_digest(ply), 0.05, 0).is_file()


def test_an_unreadable_cache_entry_is_recomputed(tmp_path, monkeypatch):
  monkeypatch.setattr(shapes, "_COACD_CACHE", {})
  ply = tmp_path / "nontextured.ply"
  _mesh_ply(ply, BOX)
  cache = tmp_path / "cache"
  path = shapes.decomposition_path(cache, shapes.file_digest(ply), 0.05, 0)
  path.parent.mkdir(parents=True)
  path.write_bytes(b"not an npz")
  dec = SplitDecomposer()
  assert len(shapes.model_pieces(ply, "coacd", cache_dir=cache, decomposer=dec)) == 2
  assert dec.calls == 1
  with np.load(path) as z:  # rewritten
    assert int(z["count"]) == 2


def test_the_default_cache_dir_follows_the_environment(tmp_path, monkeypatch):
  monkeypatch.setenv(shapes.CACHE_ENV, str(tmp_path / "c"))
  assert shapes.default_cache_dir() == tmp_path / "c"
  monkeypatch.delenv(shapes.CACHE_ENV)
  monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
  assert shapes.default_cache_dir() == tmp_path / "x" / "graspjax" / "decompositions"


def test_without_coacd_the_error_names_the_file(tmp_path, monkeypatch):
  import importlib.util

  if importlib.util.find_spec("coacd") is not None:
    pytest.skip("coacd is installed")
  monkeypatch.setattr(shapes, "_COACD_CACHE", {})
  ply = tmp_path / "nontextured.ply"
  _mesh_ply(ply, BOX)
  with pytest.raises(shapes.ShapeError, match=r"nontextured.ply: .*pip install coacd"):
    shapes.model_pieces(ply, "coacd", cache_dir=tmp_path / "cache")
